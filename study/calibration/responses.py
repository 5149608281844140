"""Fitting the response model offline: an ordered probit per Likert item (statsmodels' ``OrderedModel``) of the
features stored with every simulated answer, against the paper's cell means and standard errors.

No new simulation is needed: each simulated answer is stored with the ``study.responses.Features`` of the
treatment it rates (the pilot's ``simulated_answers`` event), so the pilots a calibration ran give, per task and
treatment, every participant's features. The paper gives per cell (task x treatment x item) only the mean m and
standard error s of n answers; the fit takes the cell's answers to be spread as the discretised normal on the
scale whose mean is m and whose SD is s sqrt(n) (``cell_distribution``), and maximises the likelihood of those
aggregate answers under the model:

    P(answer <= k | x) = Phi(tau_k - x . beta)     (ordered probit; x: the item's features, beta per feature,
                                                     tau_1 < ... < tau_{K-1} the thresholds)
    log L = sum over cells c, answers k of  n q_c(k) log( mean over the cell's participants i of P(k | x_i) )
            - sum_j (beta_j - beta0_j)^2 / (2 prior_sd^2) - sum_k (tau_k - tau0_k)^2 / (2 prior_sd^2)

The cell's answer probability is the mean over its participants (the paper's cell is a mixture of people, not one
person). The probit is the answer model of ``study.responses`` (``ResponseModel``) in other units: an answer's
value is 4 + w . x plus a person's bias, item bias and noise, normal with SD sd = ``ResponseModel.probit_unit``
together, cut at c_1 < ... < c_6, so P(answer <= k | x) = Phi((c_k - 4 - w . x) / sd): beta = w / sd and
tau_k = (c_k - 4) / sd. The prior is centred on a model (the hand-set ``HAND_SET_RESPONSES`` by default) in
those units, and ``fitted_model`` turns the fit back into a ``ResponseModel`` (w = beta sd, c_k = 4 + tau_k sd,
the style's distributions the prior model's: the probit fixes the noise as its unit), which
``responses_toml`` writes as the ``[responses]`` table a pilot reads. ``OrderedModel`` gives the model (its
probabilities, its threshold parameterisation) and its maximum-likelihood fit; this module only replaces the
likelihood by the aggregate one.
With individual answers (a real study's), ``fit_individual`` is OrderedModel's own fit.

Features the data cannot fit (constant, or made up of the others and a constant: with few participants) keep
their prior and are listed as such.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sqlite3
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from study.errors import UserError
from study.responses import FEATURE_NAMES, HAND_SET_RESPONSES, ItemResponse, ResponseModel

if TYPE_CHECKING:
    from study.calibration.spec import CalibrationSpec

HAND_SET_NOISE = HAND_SET_RESPONSES.probit_unit  # the hand-set bias, item bias and noise SDs together
DEFAULT_PRIOR_SD = 1.0  # probit units: a feature's full range moves the answer by about a scale point per unit
PAPER_N = 18


@dataclass(frozen=True)
class AnswerRecord:
    """One simulated answer: participant, task, treatment, the features (``Features.as_dict``) and the answers
    ({item: value})."""

    participant: str
    task: str
    treatment: str
    features: Mapping[str, float]
    answers: Mapping[str, int]


@dataclass(frozen=True)
class ItemFit:
    """The fitted ordered probit of one item: its features, their coefficients (probit units per unit of the
    feature) and standard errors (NaN where the fit gives none), those left at the prior (constant
    or collinear in the data), the K - 1 thresholds (probit units) and their standard errors, and per cell
    (task, treatment) the paper's mean and the fitted model's mean."""

    item: str
    features: tuple[str, ...]
    coefficients: tuple[float, ...]
    standard_errors: tuple[float, ...]
    thresholds: tuple[float, ...]
    fixed: tuple[str, ...]
    cells: tuple[tuple[str, str, float, float], ...] = field(default_factory=tuple)
    converged: bool = True
    threshold_errors: tuple[float, ...] = ()


def item_features(item: str, prior: ResponseModel = HAND_SET_RESPONSES) -> tuple[str, ...]:
    """The features the prior model lets an item depend on (``ResponseModel.feature_weights``: collaboration's
    are those of the items it combines); every feature for an item the model does not know."""
    return tuple(prior.feature_weights(item)) or FEATURE_NAMES


def hand_set_prior(item: str, features: Sequence[str], levels: int,
                   prior: ResponseModel = HAND_SET_RESPONSES) -> tuple[np.ndarray, np.ndarray]:
    """(beta0 per feature, tau0 per threshold) of the ``prior`` model in probit units (module docstring): its
    weights and cut points over its ``probit_unit``; an item it lacks gets 0 weights and the even cut points
    (on a scale of ``levels`` answers other than 7 too)."""
    unit = prior.probit_unit
    weights = prior.feature_weights(item)
    beta0 = np.array([weights.get(f, 0.0) / unit for f in features])
    middle = (levels + 1) / 2.0
    cuts = prior.cut_points_for(item)
    if len(cuts) != levels - 1:
        cuts = tuple(k + 0.5 for k in range(1, levels))
    tau0 = np.array([(c - middle) / unit for c in cuts])
    return beta0, tau0


def fitted_model(fits: Sequence[ItemFit], prior: ResponseModel = HAND_SET_RESPONSES) -> ResponseModel:
    """The ``ResponseModel`` of the fits: each fitted item's weights beta sd and cut points 4 + tau sd (scale
    points, sd the prior's ``probit_unit``) on the features alone (an item that combined others gets their
    features' weights, no combines); the items not fitted and the style's distributions the prior's. A fit
    with other than 6 thresholds (a scale other than 1-7) is refused: the model's cut points are on 1-7."""
    unit = prior.probit_unit
    items = dict(prior.items)
    for f in fits:
        if len(f.thresholds) != len(HAND_SET_RESPONSES.cut_points_for(f.item)):
            raise UserError(f"the fit of {f.item} has {len(f.thresholds)} thresholds; the response model's cut "
                            "points are those of a 1-7 scale (6)")
        items[f.item] = ItemResponse({name: float(b * unit) for name, b in zip(f.features, f.coefficients,
                                                                                  strict=True)},
                                     {}, tuple(float(4.0 + t * unit) for t in f.thresholds))
    return dataclasses.replace(prior, items=items)


def cell_distribution(mean: float, se: float, n: int, low: int = 1, high: int = 7) -> np.ndarray:
    """The answer probabilities on low..high of the discretised normal (a latent normal rounded to the nearest
    answer, clipped to the scale) whose mean is ``mean`` and SD ``se`` sqrt(n): what a cell's mean and standard
    error say of its answers."""
    from scipy import optimize, stats

    levels = np.arange(low, high + 1, dtype=float)
    sd_target = max(se * math.sqrt(n), 1e-3)
    edges = np.concatenate([[-np.inf], levels[:-1] + 0.5, [np.inf]])

    def probs(mu: float, sigma: float) -> np.ndarray:
        return np.diff(stats.norm.cdf((edges - mu) / sigma))

    def miss(z: np.ndarray) -> float:
        p = probs(float(z[0]), math.exp(float(z[1])))
        m = float(p @ levels)
        sd = math.sqrt(max(float(p @ (levels - m) ** 2), 1e-12))
        return (m - mean) ** 2 + (sd - sd_target) ** 2

    best = optimize.minimize(miss, np.array([mean, math.log(sd_target)]), method="Nelder-Mead",
                             options={"xatol": 1e-6, "fatol": 1e-10, "maxiter": 2000})
    p = probs(float(best.x[0]), math.exp(float(best.x[1])))
    return np.asarray(p / p.sum())


def _ordered_model_class() -> Any:
    from statsmodels.miscmodels.ordinal_model import OrderedModel

    class CellOrderedModel(OrderedModel):  # type: ignore[misc]  # statsmodels is untyped
        """``OrderedModel`` whose likelihood is that of cell answer distributions (module docstring)."""

        def __init__(self, endog: Any, exog: Any, cell_rows: Sequence[np.ndarray], shares: np.ndarray,
                     cell_n: np.ndarray, beta0: np.ndarray, tau0: np.ndarray, prior_sd: float) -> None:
            super().__init__(endog, exog, distr="probit")
            self.cell_rows, self.shares, self.cell_n = list(cell_rows), shares, cell_n
            self.beta0, self.tau0, self.prior_sd = beta0, tau0, prior_sd

        def loglike(self, params: np.ndarray) -> float:
            prob = self.predict(params)
            mixed = np.vstack([prob[rows].mean(axis=0) for rows in self.cell_rows])
            ll = float((self.cell_n[:, None] * self.shares * np.log(np.clip(mixed, 1e-300, None))).sum())
            k = len(self.beta0)
            tau = self.transform_threshold_params(params)[1:-1]
            prior = ((params[:k] - self.beta0) ** 2).sum() + ((tau - self.tau0) ** 2).sum()
            return ll - 0.5 * float(prior) / self.prior_sd**2

        def loglikeobs(self, params: np.ndarray) -> np.ndarray:
            # The likelihood is of cells, not rows: spread over the rows so that sums agree.
            return np.full(self.exog.shape[0], self.loglike(params) / self.exog.shape[0])

        def score(self, params: np.ndarray) -> np.ndarray:
            from statsmodels.tools.numdiff import approx_fprime

            return np.asarray(approx_fprime(params, self.loglike, centered=True)).ravel()

    return CellOrderedModel


def fit_cells(features: np.ndarray, cell_of_row: Sequence[int], shares: np.ndarray, cell_n: Sequence[float],
              beta0: np.ndarray, tau0: np.ndarray, prior_sd: float = DEFAULT_PRIOR_SD
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """Fit the ordered probit to aggregate answers. features: rows of the item's features (one per simulated
    answer); cell_of_row: each row's cell (0 .. C - 1); shares: C x K answer probabilities per cell; cell_n: the
    answers each cell's shares stand for. Returns (beta, its standard errors, thresholds, converged); the
    thresholds' standard errors are ``threshold_errors`` of the same fit (``fit_cells_full``)."""
    beta, bse, thresholds, _, converged = fit_cells_full(features, cell_of_row, shares, cell_n, beta0, tau0,
                                                         prior_sd)
    return beta, bse, thresholds, converged


def fit_cells_full(features: np.ndarray, cell_of_row: Sequence[int], shares: np.ndarray, cell_n: Sequence[float],
                   beta0: np.ndarray, tau0: np.ndarray, prior_sd: float = DEFAULT_PRIOR_SD
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool]:
    """``fit_cells`` with the thresholds' standard errors too (the delta method through OrderedModel's
    parameterisation tau_1, log(tau_2 - tau_1), ...): (beta, its SEs, thresholds, their SEs, converged)."""
    model_class = _ordered_model_class()
    levels = shares.shape[1]
    cells = np.asarray(cell_of_row)
    rows = [np.flatnonzero(cells == c) for c in range(shares.shape[0])]
    if any(len(r) == 0 for r in rows):
        raise UserError("a Likert target's task and treatment has no simulated answers to fit it with")
    # OrderedModel needs an endog with every level; the likelihood above never reads it.
    endog = pd.Series(pd.Categorical(np.arange(len(cells)) % levels + 1, categories=range(1, levels + 1),
                                     ordered=True))
    model = model_class(endog, pd.DataFrame(features), rows, shares, np.asarray(cell_n, dtype=float), beta0, tau0,
                        prior_sd)
    start = np.concatenate([beta0, [tau0[0]], np.log(np.clip(np.diff(tau0), 1e-3, None))])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = model.fit(start_params=start, method="bfgs", maxiter=500, disp=False)
    params = np.asarray(result.params, dtype=float)
    k = features.shape[1]
    try:
        cov = np.asarray(result.cov_params(), dtype=float)
        # d tau_j / d params: 1 for tau_1's own, exp(p) for each log-increment below j.
        jac = np.zeros((levels - 1, len(params)))
        jac[:, k] = 1.0
        for j in range(1, levels - 1):
            jac[j:, k + j] = math.exp(params[k + j])
        bse = np.sqrt(np.clip(np.diag(cov)[:k], 0.0, None))
        tse = np.sqrt(np.clip(np.diag(jac @ cov @ jac.T), 0.0, None))
    except (ValueError, np.linalg.LinAlgError):
        bse, tse = np.full(k, np.nan), np.full(levels - 1, np.nan)
    thresholds = np.asarray(model.transform_threshold_params(params)[1:-1], dtype=float)
    converged = bool(result.mle_retvals.get("converged", True))
    return params[:k], bse, thresholds, tse, converged


def fit_individual(features: np.ndarray, answers: Sequence[int], levels: int) -> tuple[np.ndarray, np.ndarray]:
    """OrderedModel's own probit fit to individual answers (1 .. levels): (beta, thresholds)."""
    from statsmodels.miscmodels.ordinal_model import OrderedModel

    endog = pd.Series(pd.Categorical(np.asarray(answers), categories=range(1, levels + 1), ordered=True))
    model = OrderedModel(endog, pd.DataFrame(features), distr="probit")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = model.fit(method="bfgs", maxiter=500, disp=False)
    params = np.asarray(result.params, dtype=float)
    k = features.shape[1]
    return params[:k], np.asarray(model.transform_threshold_params(params)[1:-1], dtype=float)


def read_answers(db_paths: Sequence[Path | str]) -> list[AnswerRecord]:
    """Every simulated answer stored in the pilot databases, with its features (participant codes prefixed by
    the database's index: P01 of two pilots are two people); a feature the pilot stored before it existed
    (``robot_share``) derived from what it stored (``study.pilot.stored_features``)."""
    from study.pilot import ANSWER_EVENT, stored_features
    from study.responses import FEATURE_NAMES
    from study.storage import StudyStore

    records = []
    for index, db in enumerate(db_paths):
        if not Path(db).is_file():
            raise UserError(f"{db}: no such pilot database")
        conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
        try:
            rows = conn.execute("SELECT code, payload FROM events WHERE kind = ? ORDER BY id",
                                (ANSWER_EVENT,)).fetchall()
        except sqlite3.Error as exc:
            raise UserError(f"{db}: not a study database ({exc})") from None
        finally:
            conn.close()
        answers = []
        for code, payload in rows:
            data = json.loads(payload)
            parts = str(data.get("step", "")).split("/")
            if len(parts) == 4 and parts[0] == "task":
                answers.append((str(code), parts[1], parts[2], data))
        if any(set(FEATURE_NAMES) - set(data["features"]) for *_, data in answers):
            with StudyStore.open(Path(db), verify=False) as store:
                features = [stored_features(store, code, task, treatment, data["features"]).as_dict()
                            for code, task, treatment, data in answers]
        else:
            features = [data["features"] for *_, data in answers]
        records += [AnswerRecord(f"{index}:{code}", task, treatment, feats, data["answers"])
                    for (code, task, treatment, data), feats in zip(answers, features, strict=True)]
    return records


@dataclass(frozen=True)
class LikertCell:
    """A Likert target: task, treatment, item, the paper's mean and standard error (None: not given)."""

    task: str
    treatment: str
    item: str
    mean: float
    se: float | None


def likert_cells(spec: CalibrationSpec) -> list[LikertCell]:
    """The cells the response fit fits: the fit targets that are a Likert item's mean (``[targets.*]`` only:
    a held-out target is never fitted)."""
    return [LikertCell(str(t.keys["task"]), str(t.keys["treatment"]), str(t.keys["measure"]), t.value, t.se)
            for t in spec.response_targets if t.statistic == "mean" and not t.held_out]


def fit_responses(records: Sequence[AnswerRecord], cells: Sequence[LikertCell], *, n: int = PAPER_N,
                  scale: tuple[int, int] = (1, 7), prior_sd: float = DEFAULT_PRIOR_SD,
                  default_se: float = 0.35, prior: ResponseModel = HAND_SET_RESPONSES) -> list[ItemFit]:
    """Fit each item of ``cells`` (module docstring) on the simulated ``records``, the prior centred on
    ``prior``. n: the paper's answers per cell; a cell without a standard error is taken to have
    ``default_se`` (about Table I's typical one)."""
    low, high = scale
    levels = high - low + 1
    fits = []
    for item in dict.fromkeys(c.item for c in cells):
        mine = [c for c in cells if c.item == item]
        wanted = item_features(item, prior)
        rows, cell_of_row = [], []
        for index, cell in enumerate(mine):
            for r in records:
                if r.task == cell.task and r.treatment == cell.treatment:
                    if any(f not in r.features for f in wanted):  # never a silent 0 for a feature not stored
                        raise UserError(f"{r.participant} {r.task} {r.treatment}: the answer's features lack "
                                        f"{', '.join(f for f in wanted if f not in r.features)}")
                    rows.append([float(r.features[f]) for f in wanted])
                    cell_of_row.append(index)
        if not rows:
            raise UserError(f"no simulated answers for item {item} in the targets' tasks and treatments")
        x = np.array(rows)
        varies = _identified(x)
        used = tuple(wanted[j] for j in varies)
        fixed = tuple(f for f in wanted if f not in used)
        beta0_all, tau0 = hand_set_prior(item, wanted, levels, prior)
        shares = np.vstack([cell_distribution(c.mean, c.se if c.se is not None else default_se, n, low, high)
                            for c in mine])
        if varies:
            beta, bse, tau, tse, converged = fit_cells_full(x[:, varies], cell_of_row, shares, [n] * len(mine),
                                                            beta0_all[varies], tau0, prior_sd)
        else:
            beta, bse, tau, tse, converged = np.empty(0), np.empty(0), tau0, np.full(len(tau0), np.nan), True
        coefficients = dict(zip(used, beta, strict=True))
        errors = dict(zip(used, bse, strict=True))
        full_beta = np.array([coefficients.get(f, beta0_all[j]) for j, f in enumerate(wanted)])
        predicted = _cell_means(x, np.asarray(cell_of_row), full_beta, tau, len(mine), low)
        fits.append(ItemFit(item, wanted, tuple(float(v) for v in full_beta),
                            tuple(float(errors.get(f, math.nan)) for f in wanted), tuple(float(t) for t in tau),
                            fixed, tuple((c.task, c.treatment, c.mean, float(p)) for c, p in
                                         zip(mine, predicted, strict=True)), converged,
                            tuple(float(e) for e in tse)))
    return fits


def _identified(x: np.ndarray) -> list[int]:
    """The columns of ``x`` that the data can fit: each one added in order while it raises the rank of [1, kept
    columns] (a constant column, or one the others and a constant make up, is left at its prior; OrderedModel
    refuses a constant in the model)."""
    kept: list[int] = []
    for j in range(x.shape[1]):
        trial = np.column_stack([np.ones(len(x)), x[:, [*kept, j]]])
        if np.linalg.matrix_rank(trial, tol=1e-9) == len(kept) + 2:
            kept.append(j)
    return kept


def _cell_means(x: np.ndarray, cells: np.ndarray, beta: np.ndarray, tau: np.ndarray, count: int,
                low: int) -> list[float]:
    """The model's mean answer per cell, averaged over the cell's rows."""
    from scipy import stats

    eta = x @ beta
    cum = stats.norm.cdf(np.concatenate([tau, [np.inf]])[None, :] - eta[:, None])
    prob = np.diff(np.concatenate([np.zeros((len(eta), 1)), cum], axis=1), axis=1)
    values = np.arange(low, low + prob.shape[1])
    answer = prob @ values
    return [float(answer[cells == c].mean()) for c in range(count)]


def responses_toml(model: ResponseModel, fits: Sequence[ItemFit], header: str) -> str:
    """The fitted ``model`` as the ``[responses]`` table a pilot reads (``ResponseModel.from_mapping``), under
    a comment ``header`` and, per fitted item, a comment line: the features left at the prior and whether
    the fit converged."""
    import tomli_w

    lines = [*header.splitlines(), "", "Per fitted item (weights and cut points in scale points, the probit's unit "
             f"{model.probit_unit:.4f} scale points):"]
    for f in fits:
        lines.append(f"  {f.item}: {'converged' if f.converged else 'DID NOT CONVERGE'}"
                     + (f"; left at the prior: {', '.join(f.fixed)}" if f.fixed else ""))
    return "".join(f"# {line}\n".replace("# \n", "#\n") for line in lines) + "\n" + tomli_w.dumps(
        {"responses": model.to_mapping()})
