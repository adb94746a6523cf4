"""The current-cycle loop sampled at the communication step: one stability criterion.

A digital controller samples ``u(t_i) = lambda(t_i) K (x_ref - x)(t_i)`` and
holds it over the step (zero-order hold).  The sampled loop is *as stable
as the continuous one* at step ``h`` when, for the smallest and the largest
gain weight ``lambda`` met on the trial,

    rho(A_d - lambda B_d K) <= max(1, max|exp(s h)|) * (1 + margin),

``s`` the continuous loop's poles and ``margin = ln 2 * h / T``: sampling
may add at most a factor 2 of growth over the whole trial of length ``T``
(``1e-9`` per step without a horizon).  A continuous loop that is itself
slowly unstable (D-type feedback leaves gravity's pole near +0.005 rad/s)
is not blamed on the sampling.

The refusal of ``ilc run --placement master`` (:func:`check_sampled_loop`)
and the critical step of ``ilc analyze`` (:func:`critical_step`) both use
:func:`loop_stability`, so they cannot disagree.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from types import SimpleNamespace
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from ..errors import ConfigurationError
from ..plant.vocabulary import Actuation
from .expm import expm_stack

if TYPE_CHECKING:   # the laws import the analysis: no import of them at run time
    import control

    from ..laws.operators import Gain

__all__ = ["zoh", "gain_weights", "growth_margin", "LoopStability", "loop_stability",
           "largest_step", "critical_step", "sampled_loop_radius", "digital_gain_limit",
           "check_sampled_loop", "model_actuation", "sampled_loop_matrix"]


def zoh(A, B, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation ``(A_d, B_d)`` at step ``h``."""
    A, B = np.asarray(A, float), np.asarray(B, float)
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    # numpy's stacked products, not scipy.linalg.expm: its products of these small
    # matrices wake OpenBLAS's threads, which then spin (most of the CPU of a scan)
    E = expm_stack((M * h)[None])[0]
    return E[:n, :n], E[:n, n:]


def _rho(M) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(M)))) if np.size(M) else 0.0


def sampled_loop_matrix(Ad, Bd, K, w: float = 1.0, K_prev=None, delay: int = 0
                        ) -> np.ndarray:
    """The sampled loop ``c_i = w K e_i - K_prev c_{i-1}``, applied at sample ``i + delay``.

    With ``e = -x`` (deviation coordinates): ``Ad - w Bd K`` without
    ``K_prev`` and delay; otherwise the state is ``[x; c_{i-1}]``, augmented by
    the controller's previous output (the pending one with a delay).  The
    one definition of that loop: the stability criterion here, the hardware
    certificates (:func:`ilc.analysis.hardware.sampled_closed_loop`) and the
    hardware law's model (:class:`ilc.laws.hardware.SampledDelayedModel`).

    Parameters
    ----------
    Ad, Bd : array_like
        The held plant, ``(n, n)`` and ``(n, m)``.
    K : array_like, shape (m, n)
        Gain on the states.
    w : float
        Gain weight ``exp(n t)``.
    K_prev : array_like, shape (m, m), optional
        Gain on the previous output (None or zeros: none).
    delay : {0, 1}

    Returns
    -------
    ndarray, shape (n, n) or (n + m, n + m)
    """
    if delay == 0 and (K_prev is None or not np.any(K_prev)):
        return Ad - w * Bd @ K
    Kc = np.zeros((Bd.shape[1],) * 2) if K_prev is None else np.asarray(K_prev, float)
    top = [Ad, Bd] if delay else [Ad - w * Bd @ K, -Bd @ Kc]
    return np.block([top, [-w * K, -Kc]])


def gain_weights(rate: float, horizon: float) -> list[float]:
    """The smallest and largest weight ``exp(n t)`` on ``[0, T]`` (one value if equal)."""
    return sorted({1.0, float(np.exp(rate * horizon))})


def growth_margin(h: float, horizon: float) -> float:
    """Extra growth per step sampling may add: a factor 2 over the trial (1e-9 without one)."""
    return float(np.log(2.0) * h / horizon) if horizon > 0 else 1e-9


def model_actuation(sys) -> Actuation:
    """The reading of a linear model from its number of inputs."""
    return Actuation.FULL if np.asarray(sys.B).shape[1] == 2 else Actuation.MOTOR


def _actuated_gain(sys, gain, actuation) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """``(A, B, K, rate)`` with ``K`` the gain rows of the model's inputs.

    A gain (``Gain`` or array) on the full torque vector is restricted to the
    actuated rows; an array already shaped (inputs, states) is used as it is
    (small models in tests and by-hand checks).
    """
    A, B = np.asarray(sys.A, float), np.asarray(sys.B, float)
    K = np.asarray(getattr(gain, "K", gain), dtype=float)      # a Gain, or its matrix
    rate = float(getattr(gain, "rate", 0.0))
    if K.shape == (B.shape[1], A.shape[0]) and actuation is None:
        return A, B, K, rate
    act = model_actuation(sys) if actuation is None else Actuation.parse(actuation)
    if B.shape[1] != len(act.channels):
        raise ConfigurationError(f"the model has {B.shape[1]} inputs, the {act.value} "
                                 f"reading {len(act.channels)}")
    return A, B, act.restrict(K), rate


def _previous_gain(gain, B, actuation) -> np.ndarray | None:
    """The actuated block of a Gain's ``K_prev`` (None: none, or a bare matrix ``K``)."""
    Kc = getattr(gain, "K_prev", None)
    if Kc is None or not np.any(Kc):
        return None
    Kc = np.asarray(Kc, float)
    if Kc.shape == (B.shape[1],) * 2:
        return Kc
    act = model_actuation(SimpleNamespace(B=B)) if actuation is None \
        else Actuation.parse(actuation)
    ch = list(act.channels)
    return act.check_gain("feedback gain K_prev", Kc)[np.ix_(ch, ch)]


@dataclass(frozen=True)
class LoopStability:
    """The criterion at one step: the worst gain weight's numbers.

    Attributes
    ----------
    h : float
    stable : bool
    rho : float
        Largest discrete closed-loop eigenvalue modulus (over the weights).
    allowed : float
        What the criterion allows at that weight.
    weight : float
        The gain weight where ``rho / allowed`` is largest.
    fastest_pole : float
        Largest continuous closed-loop pole modulus (rad/s) at that weight.
    """

    h: float
    stable: bool
    rho: float
    allowed: float
    weight: float
    fastest_pole: float


def loop_stability(A: ArrayLike, B: ArrayLike, K: ArrayLike, rate: float, h: float,
                   horizon: float = 0.0,
                   discrete: tuple[np.ndarray, np.ndarray] | None = None,
                   K_prev: ArrayLike | None = None, delay: int = 0) -> LoopStability:
    """Evaluate the criterion of the module docstring for the actuated gain ``K`` at ``h``.

    Parameters
    ----------
    A : array_like, shape (n, n)
        Continuous state matrix.
    B : array_like, shape (n, m)
        Continuous input matrix (the actuated torques).
    K : array_like, shape (m, n)
        The actuated rows of the feedback gain, ``u = lambda(t) K (x_ref - x)``.
    rate : float
        Exponent ``n`` of the gain weight ``lambda(t) = exp(n t)``.
    h : float
        Sampling step.
    horizon : float, optional
        Trial length ``T`` (for the gain weights and the margin; 0: none).
    discrete : (ndarray, ndarray), optional
        ``zoh(A, B, h)`` when already computed (scans over gains at one step).
    K_prev : array_like, shape (m, m), optional
        The controller's gain on its previous output, ``c_i = lambda K e_i -
        K_prev c_{i-1}`` (:class:`~ilc.laws.operators.Gain`); the continuous
        loop compared against is ``K``'s alone.
    delay : {0, 1}, optional
        Controller samples between a measurement and its output.

    Returns
    -------
    LoopStability
        The numbers at the worst gain weight.
    """
    Ad, Bd = zoh(A, B, h) if discrete is None else discrete
    margin = growth_margin(h, horizon)
    worst = None
    for w in gain_weights(rate, horizon):
        poles = np.linalg.eigvals(A - w * B @ K)
        rho_c = float(np.max(np.abs(np.exp(poles * h))))
        rho = _rho(sampled_loop_matrix(Ad, Bd, K, w, K_prev, delay))
        allowed = max(1.0, rho_c) * (1.0 + margin)
        if worst is None or rho / allowed > worst.rho / worst.allowed:
            worst = LoopStability(h, rho <= allowed, rho, allowed, w,
                                  float(np.max(np.abs(poles))))
    return worst


def largest_step(ok: Callable[[float], bool], h_max: float, rtol: float = 1e-6,
                 h_min: float = 1e-15) -> float:
    """Largest ``h <= h_max`` with ``ok(h)`` true, by bisection on a log scale.

    Parameters
    ----------
    ok : callable(float) -> bool
        Assumed true below some step and false above it (the sampled
        loop's stability).
    h_max : float
        Largest step tried (returned when ``ok(h_max)``).
    rtol : float, optional
        Relative width of the final bracket.
    h_min : float, optional
        Smallest step tried.

    Returns
    -------
    float
        The step; 0 when no step down to ``h_min`` is ok.
    """
    if ok(h_max):
        return h_max
    hi = h = h_max
    while not ok(h):
        hi = h
        h /= 4.0
        if h < h_min:
            return 0.0
    lo = h
    for _ in range(80):
        mid = np.sqrt(lo * hi)
        if ok(mid):
            lo = mid
        else:
            hi = mid
        if hi / lo < 1.0 + rtol:
            break
    return float(lo)


def critical_step(sys: control.StateSpace, gain: Gain | ArrayLike, horizon: float = 0.0,
                  actuation: Actuation | str | None = None, h_max: float = 1.0,
                  delay: int = 0) -> float:
    """Largest step at which the sampled loop is as stable as the continuous one.

    Parameters
    ----------
    sys : control.StateSpace
        Continuous model (states ``[theta1, theta2, omega1, omega2]``,
        actuated torques as inputs).
    gain : Gain
        The feedback ``exp(n t) K``.
    horizon : float
        Trial length ``T`` (for the gain weights and the margin).
    actuation : Actuation or str, optional
        Default: from the model's inputs.
    h_max : float
        Largest step considered.
    delay : {0, 1}, optional
        Controller samples between a measurement and its output.

    Returns
    -------
    float
        The critical step (0 if the loop is unstable at every step).
    """
    A, B, K, rate = _actuated_gain(sys, gain, actuation)
    Kc = _previous_gain(gain, B, actuation)
    return largest_step(lambda h: loop_stability(A, B, K, rate, h, horizon, K_prev=Kc,
                                                 delay=delay).stable, h_max)


def sampled_loop_radius(sys: control.StateSpace, gain: Gain | ArrayLike, h: float,
                        horizon: float = 0.0, actuation: Actuation | str | None = None,
                        delay: int = 0) -> dict[str, Any]:
    """Spectral radius of the current-cycle feedback sampled at step ``h``.

    Parameters
    ----------
    sys : control.StateSpace
        Continuous model (states ``[theta1, theta2, omega1, omega2]``,
        actuated torques as inputs).
    gain : Gain or array_like
        The feedback ``exp(n t) K`` (an array: ``K``, constant).
    h : float
        Sampling step.
    horizon : float, optional
        Trial length ``T`` (for the gain weights).
    actuation : Actuation or str, optional
        Default: from the model's inputs.
    delay : {0, 1}, optional
        Controller samples between a measurement and its output (the loop
        then carries the pending output, and a Gain's ``K_prev``).

    Returns
    -------
    dict
        ``rho`` (worst discrete spectral radius), ``rho_by_weight``,
        ``continuous_poles`` (at the largest weight) and ``rho_continuous``
        = ``max |exp(s h)|`` of the continuous loop (what sampling should keep).
    """
    A, B, K, rate = _actuated_gain(sys, gain, actuation)
    Ad, Bd = zoh(A, B, float(h))
    Kc = _previous_gain(gain, B, actuation)
    weights = gain_weights(rate, horizon)
    rhos = [_rho(sampled_loop_matrix(Ad, Bd, K, w, Kc, delay)) for w in weights]
    poles = np.linalg.eigvals(A - weights[-1] * B @ K)
    return {"rho": max(rhos), "rho_by_weight": dict(zip(weights, rhos, strict=True)),
            "continuous_poles": poles,
            "rho_continuous": float(np.max(np.abs(np.exp(poles * h))))}


def digital_gain_limit(sys: control.StateSpace, gain: Gain | ArrayLike, h: float,
                       horizon: float = 0.0, actuation: Actuation | str | None = None,
                       scales: ArrayLike | None = None) -> dict[str, Any]:
    """How much of a feedback gain a digital loop at step ``h`` can have.

    Scales the whole gain by ``s`` and finds the largest ``s`` for which the
    criterion holds at ``h``.

    Parameters
    ----------
    sys : control.StateSpace
        Continuous model (states ``[theta1, theta2, omega1, omega2]``,
        actuated torques as inputs).
    gain : Gain or array_like
        The feedback ``exp(n t) K`` (an array: ``K``, constant).
    h : float
        Sampling step.
    horizon : float, optional
        Trial length ``T`` (for the gain weights and the margin).
    actuation : Actuation or str, optional
        Default: from the model's inputs.
    scales : array_like, optional
        Increasing scales scanned (default 361 log-spaced from 1e-6 to 1e3);
        the largest stable one is refined by bisection.

    Returns
    -------
    dict
        ``scale`` (largest stable scale, 0 if none on the scan), ``gain``
        (``scale`` times the actuated gain rows at the largest weight),
        ``scan`` (``(scales, rho_digital, rho_allowed)`` arrays).
    """
    A, B, K, rate = _actuated_gain(sys, gain, actuation)
    if scales is None:
        scales = np.logspace(-6, 3, 361)
    h = float(h)
    discrete = zoh(A, B, h)
    checks = [loop_stability(A, B, s * K, rate, h, horizon, discrete) for s in scales]
    ok = np.array([c.stable for c in checks])
    best = 0.0
    if ok.any():
        i = int(np.max(np.nonzero(ok)[0]))
        best = float(scales[i])
        if i + 1 < len(scales):   # refine between the last stable and the next scale
            lo, hi = best, float(scales[i + 1])
            for _ in range(60):
                mid = np.sqrt(lo * hi)
                if loop_stability(A, B, mid * K, rate, h, horizon, discrete).stable:
                    lo = mid
                else:
                    hi = mid
                if hi / lo < 1.0 + 1e-6:
                    break
            best = lo
    w_max = gain_weights(rate, horizon)[-1]
    return {"scale": best, "gain": best * w_max * K,
            "scan": (np.asarray(scales), np.array([c.rho for c in checks]),
                     np.array([c.allowed for c in checks]))}


def _distinct(a: float, b: float) -> tuple[str, str]:
    """``a`` and ``b`` printed with the fewest digits (at least 4) that tell them apart."""
    for d in range(4, 18):
        x, y = f"{a:.{d}g}", f"{b:.{d}g}"
        if x != y:
            return x, y
    return repr(a), repr(b)


def check_sampled_loop(sys: control.StateSpace, gain: Gain | ArrayLike, step: float,
                       horizon: float = 0.0, actuation: Actuation | str | None = None,
                       delay: int = 0) -> float:
    """Refuse a sampled current-cycle loop that is unstable at its step.

    Parameters
    ----------
    sys : control.StateSpace
        Linear model, states ``[theta1, theta2, omega1, omega2]``.
    gain : Gain
        The feedback operator (2x4 ``K`` on ``[e1..e4]``).
    step : float
        Communication step size.
    horizon : float
        Trial length.
    actuation : Actuation or str, optional
        Default: from the model's inputs.
    delay : {0, 1}, optional
        Controller samples between a measurement and its output (with the
        Gain's ``K_prev``, the loop that runs).

    Returns
    -------
    float
        Largest discrete closed-loop eigenvalue modulus.

    Raises
    ------
    ConfigurationError
        If the criterion fails; the message gives the eigenvalue, what is
        allowed, the continuous loop's fastest pole and the critical step.
    """
    A, B, K, rate = _actuated_gain(sys, gain, actuation)
    res = loop_stability(A, B, K, rate, float(step), horizon,
                         K_prev=_previous_gain(gain, B, actuation), delay=delay)
    if not res.stable:
        h_max = critical_step(sys, gain, horizon, actuation, delay=delay)
        rho, allowed = _distinct(res.rho, res.allowed)
        raise ConfigurationError(
            f"sampled feedback is unstable at step h={step:g} s: the discretised loop "
            f"has an eigenvalue of modulus {rho} > {allowed} allowed (gain weight "
            f"{res.weight:.4g}); the continuous loop's fastest pole is "
            f"{res.fastest_pole:.4g} rad/s, and sampling needs h <= {h_max:.4g} s (the "
            f"critical step). Put this feedback inside the ClosedLoop FMU "
            f"(placement='fmu') or lower the gains")
    return sampled_loop_radius(sys, gain, step, horizon, actuation, delay)["rho"]
