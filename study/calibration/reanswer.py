"""Re-answering a pilot offline: its participants' questionnaires and preferences drawn anew under another
response model, from the features stored with every answer, without running the simulation again.

Each simulated answer is stored with the ``study.responses.Features`` of the treatment it rates (the pilot's
``simulated_answers`` event, step ``task/<task>/<treatment>/questionnaire``). ``reanswer`` draws, per stored
answer event, the answers to the pilot's questionnaire exactly as ``study.pilot.SimulatedParticipant`` draws
them (``draw_style`` seeded by (seed, code), ``ResponseModel.latent_scores``, ``answer_treatment``) under the
model given, and per task a participant stated a preference for, the preference from those answers as the pilot
computes it (``preferred_label`` over the blinded labels, in the participant's order). The seed is the pilot's
own by default, so the model that made the answers gives them back exactly; another seed draws other response
styles. A feature a pilot stored before it existed (``robot_share``) is derived from what it stored
(``study.pilot.stored_features``).

``with_answers`` puts re-answered answers and preferences into a pilot's ``PilotTables`` in place of the
stored ones (the Likert measures and the preference table), leaving time, input and failures as they are.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path

import pandas as pd

from study.calibration.statistics import PilotTables
from study.errors import UserError
from study.responses import (
    ResponseModel,
    ResponseStyle,
    answer_treatment,
    draw_style,
    preferred_label,
)


@dataclass(frozen=True)
class Reanswered:
    """A pilot's answers and preferences drawn anew. answers: {(code, task, treatment): {item: answer on the
    questionnaire's scale}} (the protocol's names); preferences: {(code, task): the preferred treatment's name,
    or None for no preference}; seed: the seed of the response styles."""

    answers: Mapping[tuple[str, str, str], Mapping[str, int]]
    preferences: Mapping[tuple[str, str], str | None]
    seed: int


def reanswer(db_path: Path | str, model: ResponseModel, seed: int | None = None) -> Reanswered:
    """Every stored questionnaire of the pilot in ``db_path`` answered anew under ``model``, and every stated
    preference chosen anew from those answers (module docstring); ``seed``: the response styles' seed, the
    pilot's own when None. UserError for a file that is not a pilot's database."""
    from study.design import roman  # the blinded labels the session asks with
    from study.pilot import ANSWER_EVENT, stored_features
    from study.storage import PILOT_EVENT, StudyStore

    if not Path(db_path).is_file():
        raise UserError(f"{db_path}: no such pilot database")
    with StudyStore.open(Path(db_path), verify=False) as store:
        questionnaire = store.protocol.questionnaire
        events = store.events()
        settings = next((e.payload for e in events if e.kind == PILOT_EVENT), None)
        if settings is None:
            raise UserError(f"{db_path}: not a pilot's database (no pilot settings stored)")
        seed = int(settings.get("seed", 0)) if seed is None else seed
        styles: dict[str, ResponseStyle] = {}
        answers: dict[tuple[str, str, str], dict[str, int]] = {}
        for event in events:
            parts = str(event.payload.get("step", "")).split("/")
            if event.kind != ANSWER_EVENT or event.participant is None or len(parts) != 4 or parts[0] != "task":
                continue
            code, task, treatment = event.participant, parts[1], parts[2]
            if code not in styles:
                styles[code] = draw_style(seed, code, model)
            # The last event of a step wins: a step answered again after a crash stored its answers again.
            latents = model.latent_scores(stored_features(store, code, task, treatment, event.payload["features"]))
            answers[(code, task, treatment)] = answer_treatment(latents, styles[code], questionnaire, task, treatment,
                                                                model)
        preferences: dict[tuple[str, str], str | None] = {}
        for stated in store.preferences():
            code = stated.participant
            order = store.allocation(code)[stated.task]
            labels = [roman(i) for i in range(len(order))]
            choice = preferred_label([answers.get((code, stated.task, t), {}) for t in order], labels, questionnaire)
            preferences[(code, stated.task)] = None if choice == "none" else order[labels.index(choice)]
    return Reanswered(answers, preferences, seed)


def with_answers(tables: PilotTables, reanswered: Reanswered, item_ids: tuple[str, ...]) -> PilotTables:
    """``tables`` with the Likert measures and the preferences of ``reanswered``; item_ids: the questionnaire's
    items in protocol order (``tables.likert`` holds their keys in the same order). A stored answer that was
    not re-answered is refused (UserError): the tables and the re-answering are of different pilots."""
    from analysis.measures import NO_PREFERENCE, task_key, treatment_key

    if len(item_ids) != len(tables.likert):
        raise UserError(f"the pilot's tables have {len(tables.likert)} Likert items, its questionnaire "
                        f"{len(item_ids)}: not the same pilot")
    item_of = dict(zip(tables.likert, item_ids, strict=True))
    by_key = {(code, task_key(task), treatment_key(treatment)): values
              for (code, task, treatment), values in reanswered.answers.items()}
    m = tables.measures.copy()
    likert = m["measure"].isin(tables.likert)
    values = []
    for code, task, treatment, measure in m.loc[likert, ["participant", "task", "treatment", "measure"]].itertuples(
            index=False):
        cell = by_key.get((code, task, treatment))
        if cell is None or item_of[measure] not in cell:
            raise UserError(f"{code} {task} {treatment} {measure}: a stored answer with no stored features to "
                            "answer it anew from")
        values.append(float(cell[item_of[measure]]))
    m.loc[likert, "value"] = values
    preferences = pd.DataFrame(
        [(code, task_key(task), NO_PREFERENCE if choice is None else treatment_key(choice))
         for (code, task), choice in reanswered.preferences.items()],
        columns=["participant", "task", "preference"])
    return replace(tables, measures=m, preferences=preferences)
