"""What is damaged in a study database: its frozen protocol and scenes against their hashes, and SQLite's own
full checks.

SQLite reads the missing tail of a file cut short as zeros, so its structure checks can pass while a stored
scene now holds NUL bytes: the sha256 stored beside every frozen file (and the protocol hash over them all,
``study.protocol.protocol_hash``) say whether the text is still what the study froze. ``hash_findings`` runs
on every open (``study.storage.gate.open_checked``: a few kilobytes hashed); ``database_findings`` adds
SQLite's full ``integrity_check`` and ``foreign_key_check`` for ``vosa-study check-db``. Each finding is one
line naming what is damaged.
"""

from __future__ import annotations

import sqlite3
from pathlib import Path

from study.errors import UserError
from study.protocol import ProtocolFile, protocol_hash, sha256_hex

# integrity_check lists at most this many problems: a badly damaged file would otherwise print thousands.
MAX_SQLITE_FINDINGS = 50


def hash_findings(conn: sqlite3.Connection) -> list[str]:
    """The frozen files whose stored text no longer matches its stored sha256, and a protocol hash that no
    longer matches the files' digests; one line each (empty when all match). sqlite3.Error when the rows
    cannot be read at all."""
    rows = conn.execute("SELECT role, relpath, sha256, content FROM protocol_files ORDER BY position").fetchall()
    meta = dict(conn.execute("SELECT key, value FROM meta").fetchall())
    findings = []
    for role, rel, sha, content in rows:
        if content is None:
            continue  # weights are hashed, not stored
        if not isinstance(content, str):
            findings.append(f"the stored {role} {rel}: not text (damaged)")
            continue
        actual = sha256_hex(content.encode("utf-8", errors="surrogatepass"))
        if actual != sha:
            nul = content.count("\x00")
            detail = f", it holds {nul} NUL byte{'s' if nul != 1 else ''}" if nul else ""
            findings.append(f"the stored {role} {rel} no longer matches its sha256 (stored {str(sha)[:12]}, now "
                            f"{actual[:12]}{detail}): its text is damaged")
    files = [ProtocolFile(str(role), str(rel), Path(str(rel)), str(sha)) for role, rel, sha, _ in rows]
    if rows and meta.get("protocol_hash") and protocol_hash(files) != meta["protocol_hash"]:
        findings.append(f"the stored protocol hash {str(meta['protocol_hash'])[:12]} does not match the digests of "
                        "the stored files: the protocol's record is damaged")
    return findings


def database_findings(conn: sqlite3.Connection) -> list[str]:
    """Everything found wrong in an open study database: SQLite's full ``integrity_check`` (every page, index
    and constraint), ``foreign_key_check``, then ``hash_findings``; one line each, empty when it is sound."""
    findings = []
    try:
        rows = [str(r[0]) for r in conn.execute(f"PRAGMA integrity_check({MAX_SQLITE_FINDINGS})")]
        if rows != ["ok"]:
            # A row may hold several problems, one per line, under a "*** in database main ***" heading.
            problems = [p.strip() for r in rows for p in r.splitlines()]
            findings += [f"sqlite integrity_check: {p}" for p in problems if p and not p.startswith("***")]
    except sqlite3.Error as exc:
        findings.append(f"sqlite integrity_check cannot run: {exc}")
    try:
        for table, rowid, parent, _ in conn.execute("PRAGMA foreign_key_check").fetchmany(MAX_SQLITE_FINDINGS):
            findings.append(f"table {table}, row {rowid}: refers to a row of {parent} that does not exist")
    except sqlite3.Error as exc:
        findings.append(f"sqlite foreign_key_check cannot run: {exc}")
    try:
        findings += hash_findings(conn)
    except sqlite3.Error as exc:
        findings.append(f"the stored protocol and scenes cannot be read (sqlite: {exc})")
    return findings


def refuse_damaged(shown: str, findings: list[str], restore: str) -> UserError:
    """The gate's one line for a database whose frozen files fail their hashes."""
    more = f" (and {len(findings) - 1} more)" if len(findings) > 1 else ""
    return UserError(f"{shown} is damaged: {findings[0]}{more}; nothing was written: {restore}; "
                     "`vosa-study check-db` lists every damage")
