"""The calibration's uncertainty: probes of the objective around the optimum, the sandwich
estimate of the curvature, the confidence intervals and the identifiability verdict
(:func:`judge`, docs/decisions.md). Part of :mod:`sim.reality.calibrate`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from sim.physics.robot_physics import PhysicalParameters
from sim.reality.objective import LATENCY, SEARCH, Objective
from sim.reality.search import BOOTSTRAP_STEP, polish

#: either way); they give the curvature estimate and the sensitivity check below.
PROBE_FACTOR = 1.25
#: noise estimate measures.
MIN_SENSITIVITY = 0.02
#: runs let it move when they follow it, not only with them held fixed.
PROFILE_ROUNDS = 4
#: its neighbouring ticks.
CONFIDENCE = 0.95
#: The latency: its bootstrap estimates spread by at most this many ticks.
MAX_LATENCY_STD_TICKS = 0.5
#: An interval that covers more than this share of the range searched (in log scale) is not an
#: identification, even when it lies inside the range: at 3 runs a robot the fit called friction
#: identified with an interval of 0.28-1.99 in a range of 0.2-2 (85 % of it), and kd over a
#: factor of 29 (73 %). Half the range is a factor of about 3.2 for friction (0.2-2).
MAX_INTERVAL_SHARE = 0.5
#: The fewest runs of every robot before a fit calls anything identified. The identifiability
#: study (docs/records/2026-12-24-identifiability.md: three fresh realities, the three example
#: robots) found a wrong "identified" at 3, 5 and 10 runs a robot, so by its declared rule the
#: minimum is more than 10. 11 is the least count that evidence does not rule out; it was not
#: measured to be enough.
MIN_RUNS_IDENTIFIED = 11


def too_few_runs(runs_per_robot: int) -> str:
    """Why nothing is identified at ``runs_per_robot`` (the fewest runs of any robot), or "" when
    there are enough (:data:`MIN_RUNS_IDENTIFIED`)."""
    if runs_per_robot >= MIN_RUNS_IDENTIFIED:
        return ""
    return (
        f"a robot has {runs_per_robot} run(s), fewer than the {MIN_RUNS_IDENTIFIED} the identifiability study "
        "asks for (at 3, 5 and 10 runs a robot it found a wrong 'identified')"
    )


@dataclass(frozen=True)
class Probe:
    """What moving one parameter alone from the optimum does to the objective.

    ``rise``: the smallest relative rise of the objective over the moves (x and / by
    :data:`PROBE_FACTOR`; the latency one tick either way). ``rise_sigmas``: the smallest rise
    in units of its run-to-run standard error (nan: a robot with a single run, so no noise
    estimate), with ``rise_dof`` degrees of freedom. ``curvature_sigma``: a one-standard-deviation
    uncertainty relative to the value (log scale, ``expm1`` of the deviation) from the sandwich
    over the continuous parameters (:func:`probe`; inf: no upward curvature; nan: the latency),
    with ``curvature_dof`` degrees of freedom (Welch-Satterthwaite over the robots' runs).
    ``profile_sigmas``: the same paired rise, in standard errors, when the other continuous
    parameters are refitted at each move (a profile, :data:`PROFILE_ROUNDS`; nan: not measured,
    or nothing else fitted), with ``profile_dof`` degrees of freedom."""

    rise: float
    rise_sigmas: float
    curvature_sigma: float
    rise_dof: float = math.nan
    curvature_dof: float = math.nan
    profile_sigmas: float = math.nan
    profile_dof: float = math.nan


def _welch_dof(terms: Sequence[float], counts: Sequence[int]) -> float:
    """Degrees of freedom of a sum of variance estimates, ``terms[g]`` from ``counts[g]`` runs
    (Welch-Satterthwaite); nan with a single run anywhere."""
    if any(n < 2 for n in counts):
        return math.nan
    total = sum(terms)
    spread = sum(v * v / (n - 1) for v, n in zip(terms, counts, strict=True))
    return total * total / spread if spread > 0 else float(sum(n - 1 for n in counts))


def _combined(per_group: Sequence[np.ndarray]) -> tuple[float, float, float]:
    """A per-run quantity combined as the objective combines errors (mean over a robot's runs,
    then over robots), the standard error of that combination over runs and its degrees of
    freedom (both nan when a robot has a single run)."""
    mean = float(np.mean([d.mean() for d in per_group]))
    if any(len(d) < 2 for d in per_group):
        return mean, math.nan, math.nan
    terms = [float(d.var(ddof=1)) / len(d) / len(per_group) ** 2 for d in per_group]
    return mean, math.sqrt(sum(terms)), _welch_dof(terms, [len(d) for d in per_group])


def _sigmas(mean: float, se: float) -> float:
    if not math.isfinite(se):
        return math.nan
    if se == 0:
        return math.inf if mean > 0 else (0.0 if mean == 0 else -math.inf)
    return mean / se


def t_quantile(dof: float, confidence: float = CONFIDENCE) -> float:
    """The two-sided Student t quantile (nan for unknown degrees of freedom)."""
    from scipy.stats import t

    if not dof > 0:
        return math.nan
    return float(t.ppf(0.5 + confidence / 2, dof))


def _weakest_rise(
    errors: Sequence[Sequence[np.ndarray]], e0: Sequence[np.ndarray], f0: float
) -> tuple[float, tuple[float, float]]:
    """Over moves (each move's per-robot run errors, against ``e0`` at the optimum, whose
    objective is ``f0``): the smallest relative rise of the objective, and the smallest rise in
    run-to-run standard errors with its degrees of freedom (a robot with a single run: nan, which
    counts as the smallest)."""
    rises, sigmas = [], []
    for e in errors:
        mean, se, dof = _combined([a - b for a, b in zip(e, e0, strict=True)])
        rises.append(mean / f0 if f0 > 0 else math.inf)
        sigmas.append((_sigmas(mean, se), dof))
    return min(rises), min(sigmas, key=lambda sd: sd[0] if not math.isnan(sd[0]) else -math.inf)


def probe(
    objective: Objective, best: PhysicalParameters, names: Sequence[str], *, max_latency: int
) -> dict[str, Probe]:
    """Per parameter, the objective around ``best`` (:class:`Probe`). The curvature estimate is a
    sandwich over the continuous parameters together: the Hessian H of the objective in log
    scale (finite differences of :data:`PROBE_FACTOR`, one extra simulation per pair) and the
    run-to-run covariance S of its gradient give the covariance H^-1 S H^-1 of the optimum, so a
    parameter that trades off against another gets the wider, marginal deviation. A parameter
    on a direction where the objective does not curve up gets inf."""
    e0 = objective.run_errors([best])[0]
    f0 = _combined(e0)[0]
    x = math.log(PROBE_FACTOR)
    out, slopes, up = {}, {}, {}
    for name in names:
        value = getattr(best, name)
        if name == LATENCY:
            moves = [replace(best, **{name: v}) for v in (value - 1, value + 1) if 0 <= v <= max_latency]
        else:
            moves = [replace(best, **{name: value * PROBE_FACTOR}), replace(best, **{name: value / PROBE_FACTOR})]
        if not moves:
            out[name] = Probe(0.0, math.nan, math.nan)
            continue
        errors = objective.run_errors(moves)
        rise, (z, dof) = _weakest_rise(errors, e0, f0)
        out[name] = Probe(rise, z, math.nan, dof)
        others = [o for o in names if o not in (name, LATENCY)]
        if name != LATENCY and others:
            refitted = [polish(objective, m, others, max_latency=max_latency, rounds=PROFILE_ROUNDS)[0] for m in moves]
            _, (z, dof) = _weakest_rise(objective.run_errors(refitted), e0, f0)
            out[name] = replace(out[name], profile_sigmas=z, profile_dof=dof)
        if name != LATENCY:
            slopes[name] = [(u - d) / (2 * x) for u, d in zip(errors[0], errors[1], strict=True)]
            up[name] = (moves[0], _combined(errors[0])[0], _combined(errors[1])[0])
    continuous = list(slopes)
    if not continuous:
        return out
    n = len(continuous)
    hessian = _hessian(objective, continuous, up, f0, x)
    # the gradient's covariance over runs, combined as the objective combines errors, per robot
    groups = len(e0)
    if any(len(e) < 2 for e in e0):
        return out
    counts = [len(e) for e in e0]
    covs = [
        np.atleast_2d(np.cov(np.stack([slopes[a][g] for a in continuous]), ddof=1)) / counts[g] / groups**2
        for g in range(groups)
    ]
    values, vectors = np.linalg.eigh(hessian)
    flat = values <= 1e-12 * max(abs(values).max(), 1e-300)
    # The cross terms come from one-sided moves (both up), which on this objective can make H
    # look flat or saddle-shaped where it is not (docs/physics.md: the 24 s benchmark's
    # friction-kp-kd direction, -4.7 mm predicted, +38 mm measured). Before calling a direction
    # flat, measure the curvature along it, centrally (two simulations each).
    ridges = [k for k in range(n) if flat[k]]
    if ridges:
        scale = [getattr(best, a) for a in continuous]
        moves = [
            replace(best, **{a: scale[i] * math.exp(sign * x * vectors[i, k]) for i, a in enumerate(continuous)})
            for k in ridges
            for sign in (1.0, -1.0)
        ]
        measured = objective(moves)
        for m, k in enumerate(ridges):
            values[k] = (measured[2 * m] + measured[2 * m + 1] - 2 * f0) / x**2
        flat = values <= 1e-12 * max(abs(values).max(), 1e-300)
    keep = vectors[:, ~flat]
    inverse = keep @ np.diag(1.0 / values[~flat]) @ keep.T
    for i, a in enumerate(continuous):
        free = bool(flat.any()) and float(np.max(np.abs(vectors[i, flat]))) >= 0.3
        terms = [float(inverse[i] @ c @ inverse[i]) for c in covs]  # this parameter's share, per robot
        variance = max(sum(terms), 0.0)
        sigma = math.inf if free else math.expm1(math.sqrt(variance))
        out[a] = replace(out[a], curvature_sigma=sigma, curvature_dof=_welch_dof(terms, counts))
    return out


def _hessian(objective: Objective, continuous: list[str], up: dict, f0: float, x: float) -> np.ndarray:
    """The objective's Hessian in log scale from the probes' moves (``up[name]``: the move up,
    the objective there and at the move down) and one simulation per pair, both moved up."""
    n = len(continuous)
    hessian = np.zeros((n, n))
    for i, a in enumerate(continuous):
        hessian[i, i] = (up[a][1] + up[a][2] - 2 * f0) / x**2
    pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
    both = [
        replace(up[continuous[i]][0], **{continuous[j]: getattr(up[continuous[j]][0], continuous[j])}) for i, j in pairs
    ]
    for (i, j), f in zip(pairs, objective(both), strict=True):
        hessian[i, j] = hessian[j, i] = (f - up[continuous[i]][1] - up[continuous[j]][1] + f0) / x**2
    return hessian


def sensitivity(objective: Objective, best: PhysicalParameters, names: Sequence[str], *, max_latency: int) -> dict:
    """Per parameter: the smallest relative rise of the error when it is moved by
    :data:`PROBE_FACTOR` either way (the latency: one tick); :func:`probe`'s ``rise``."""
    return {n: p.rise for n, p in probe(objective, best, names, max_latency=max_latency).items()}


def interval(name: str, value: float, p: Probe, bootstrap_std: float) -> tuple[float, float]:
    """The :data:`CONFIDENCE` interval of a continuous parameter: ``value`` times and divided by
    exp(h), h in log scale the larger of

    * the marginal (Wald) half-width t s, s the larger of the curvature (sandwich) deviation,
      the bootstrap deviation (relative) and the refits' resolution, t the Student quantile of
      the curvature's degrees of freedom; it widens a parameter that trades off against others;
    * the paired test's half-width: how far the parameter can move before the runs tell it from
      the fit, each run's error difference tested at the t quantile of its degrees of freedom,
      with the others held (``rise_sigmas``) and with the others refitted (``profile_sigmas``),
      the wider of the two. Near a minimum the rise grows with the square of the move and its run-to-run
      standard error with the move, so their ratio z grows in proportion to the move: the
      boundary is the probe's move times t / z. No curvature model is needed, so it also holds
      where the objective is rough at scales the curvature does not see (docs/decisions.md).

    (nan, nan) without a noise estimate; (0, inf) along a flat direction, or where a probe lowers
    the objective (not a minimum along it)."""
    if name == LATENCY:
        raise ValueError("interval: the latency is a whole number of ticks; judge it by its neighbours")
    if math.isinf(p.curvature_sigma):
        return 0.0, math.inf
    t = t_quantile(p.curvature_dof)
    if math.isnan(t) or math.isnan(p.curvature_sigma) or not value > 0:
        return math.nan, math.nan
    parts = [math.log1p(p.curvature_sigma), math.log1p(BOOTSTRAP_STEP)]
    if math.isfinite(bootstrap_std):
        parts.append(bootstrap_std / value)
    half = t * max(parts)
    for z, dof in ((p.rise_sigmas, p.rise_dof), (p.profile_sigmas, p.profile_dof)):
        t_paired = t_quantile(dof)
        if not (math.isnan(z) or math.isnan(t_paired)):
            if z <= 0:
                return 0.0, math.inf
            half = max(half, math.log(PROBE_FACTOR) * t_paired / z)
    return value * math.exp(-half), value * math.exp(half)


def judge(name: str, value: float, p: Probe, bootstrap_std: float) -> tuple[bool, str]:
    """The identifiability criterion (module docstring, docs/decisions.md): identified, and if
    not why."""
    move = "one tick" if name == LATENCY else f"{100 * (PROBE_FACTOR - 1):.0f} %"
    reasons = []
    if p.rise < MIN_SENSITIVITY:
        reasons.append(
            f"moving it by {move} changes the trajectory error by {100 * p.rise:.1f} % (< {100 * MIN_SENSITIVITY:.0f} %)"
        )
    if name == LATENCY:
        t = t_quantile(p.rise_dof)
        if math.isnan(p.rise_sigmas) or math.isnan(t):
            reasons.append("a robot has a single run: no run-to-run noise to judge it by")
        elif p.rise_sigmas < t:
            reasons.append(
                f"{move} either way raises the trajectory error by {p.rise_sigmas:.1f} run-to-run standard errors "
                f"(< {t:.2f}, the {100 * CONFIDENCE:.0f} % t quantile): the runs do not rule out the next tick"
            )
        if math.isfinite(bootstrap_std) and bootstrap_std > MAX_LATENCY_STD_TICKS:
            reasons.append(f"its bootstrap estimates spread by {bootstrap_std:.2g} ticks (> {MAX_LATENCY_STD_TICKS})")
    else:
        lo, hi = interval(name, value, p, bootstrap_std)
        box = SEARCH[name]
        if p.rise_sigmas <= 0:
            reasons.append(
                f"moving it alone by {move} lowers the trajectory error: the fit is not at a minimum along it"
            )
        elif p.profile_sigmas <= 0:
            reasons.append(
                f"moved by {move} with the other parameters refitted, the trajectory error does not rise: "
                "the runs do not bound it"
            )
        elif math.isnan(lo):
            reasons.append("a robot has a single run: no run-to-run noise to judge it by")
        elif math.isinf(hi):
            reasons.append("the objective does not curve up along it (it trades off against another parameter)")
        elif lo < box[0] or hi > box[1]:
            reasons.append(
                f"its {100 * CONFIDENCE:.0f} % interval {lo:.3g}-{hi:.3g} reaches past the range searched "
                f"({box[0]:g}-{box[1]:g}): the runs do not bound it"
            )
        elif (share := interval_share(name, lo, hi)) > MAX_INTERVAL_SHARE:
            reasons.append(
                f"its {100 * CONFIDENCE:.0f} % interval {lo:.3g}-{hi:.3g} spans {100 * share:.0f} % of the range "
                f"searched ({box[0]:g}-{box[1]:g}, log scale; at most {100 * MAX_INTERVAL_SHARE:.0f} %): the runs "
                "barely narrow it"
            )
    return not reasons, ("not identified: " + "; ".join(reasons)) if reasons else ""


def interval_share(name: str, lo: float, hi: float) -> float:
    """How much of the range searched an interval covers, in log scale (0-1; above 1 past it)."""
    box = SEARCH[name]
    return math.log(hi / lo) / math.log(box[1] / box[0])


def interval_text(lo: float, hi: float) -> str:
    if math.isnan(lo):
        return "n/a"
    return f"{lo:.3g}-{hi:.3g}" if math.isfinite(hi) else "unbounded"


def uncertainty_text(name: str, value: float, std: float) -> str:
    """A bootstrap deviation as printed: a bound "<x" where it is below the refits' resolution."""
    if not math.isfinite(std):
        return "n/a"
    if name == LATENCY:
        return f"{std:.2g}"
    resolution = BOOTSTRAP_STEP * abs(value)
    return f"<{resolution:.2g}" if std < resolution else f"{std:.3g}"


def curvature_text(value: float, relative: float) -> str:
    if math.isnan(relative):
        return "n/a"
    return "inf" if math.isinf(relative) else f"{relative * abs(value):.3g}"
