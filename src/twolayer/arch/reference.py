"""Plain NumPy references of the architecture's compiled kernels, the tests' oracles.

Each is written from the definition, not from the kernel's loops: the tests hold every
kernel equal to its reference on the same inputs and random draws.

* :func:`tracker_step`: :func:`twolayer.arch.tracker.tracker_step_nb` (one tick of the event
  tracker);
* :func:`pf_step_reference`: :func:`twolayer.arch.particles.pf_step_nb` (one update of the
  particle tracker), with :func:`splitmix_np`, :func:`uniform_np` and :func:`uniform3_np`, the
  counter-based draws of :mod:`twolayer.arch.counter_rng` for arrays of indices.

The other kernels' references are the package's NumPy functions of the same names without
the ``_nb`` suffix (:func:`twolayer.arch.coder.encode`, :func:`twolayer.arch.coder.bits`,
:func:`twolayer.arch.behaviours.hand_command`), which are also its public, vectorised API;
the controller loop's reference is the plain-Python loop of ``tests/arch/test_loop.py``.
"""

from __future__ import annotations

import math

import numpy as np

from twolayer.arch.coder import N_PSEUDO
from twolayer.arch.config import TrackerConfig
from twolayer.arch.counter_rng import MASK21, U21, U53, splitmix
from twolayer.arch.observation_table import ParticleMap
from twolayer.arch.particles import (
    _COS,
    _FRESH_TRIGGER,
    _INJECT_BASE,
    _M_FAST,
    _M_N,
    _M_SINCE,
    _M_SLOW,
    _M_STAMP,
    _M_STEPPED,
    _P_FAST,
    _P_FIELD_INV_RES,
    _P_GOAL,
    _P_INJECT,
    _P_INV_RES,
    _P_JITTER,
    _P_LUT,
    _P_MOVE,
    _P_NMAX,
    _P_NMIN,
    _P_PER_STATE,
    _P_RING,
    _P_SLOW,
    _P_TURN,
    _RESAMPLE_INDEX,
    _RESIZE_UPDATES,
    _SIN,
    _TRIG_N,
    _bin_grid,
    _pose_bin,
)
from twolayer.arch.tracker import (
    TS_EVENTS,
    TS_LAST_OBS,
    TS_MOST_LIKELY,
    EventModel,
    reward_of,
    tracker_arrays,
)
from twolayer.sim import kernels

__all__ = ["pf_step_reference", "splitmix_np", "tracker_step", "uniform3_np", "uniform_np"]


# ---- the event tracker ----------------------------------------------------------------------


def tracker_step(
    belief: np.ndarray,
    model: EventModel,
    a: int,
    o: int,
    config: TrackerConfig,
    ts: np.ndarray,
    hazard: np.ndarray | None = None,
) -> tuple[np.ndarray, int]:
    """NumPy reference of :func:`twolayer.arch.tracker.tracker_step_nb`: returns (new
    belief, reward); updates ``ts``.
    ``hazard`` (A, S) replaces the configuration's per-tick hazard when given (the loop
    passes 0 while a behaviour runs on past its state change)."""
    b = np.asarray(belief, dtype=float)
    own, likelihood = tracker_arrays(model, config)
    hazard = own if hazard is None else hazard
    h = hazard[a]
    flow = h * b
    moving = np.where(b > config.prune, flow, 0.0)
    pred = b - moving + moving @ model.T[a]
    pred = pred / pred.sum()
    ts[TS_EVENTS] += flow.sum()
    code = config.rule_code
    if code == 0 or o != int(ts[TS_LAST_OBS]) or (code == 2 and ts[TS_EVENTS] >= config.event_mass):
        post = pred * likelihood[o]
        pred = post / post.sum() if post.sum() > 0 else likelihood[o] / likelihood[o].sum()
        ts[TS_LAST_OBS] = o
        ts[TS_EVENTS] = 0.0
    old = int(ts[TS_MOST_LIKELY])
    new = int(np.argmax(pred))
    ts[TS_MOST_LIKELY] = new
    return pred, reward_of(model.expected, a, old, new)


# ---- the counter-based draws ----------------------------------------------------------------


def splitmix_np(seed: np.uint64, tick: int, index: np.ndarray, draw: int) -> np.ndarray:
    """:func:`~twolayer.arch.counter_rng.splitmix` for an array of indices (uint64
    wrap-around is intended)."""
    idx = np.asarray(index, dtype=np.uint64)
    with np.errstate(over="ignore"):
        return np.asarray(
            splitmix.py_func(np.uint64(seed), np.uint64(tick), idx, np.uint64(draw)),
            dtype=np.uint64,
        )


def uniform3_np(
    seed: np.uint64, tick: int, index: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`~twolayer.arch.counter_rng.uniform3` for an array of indices."""
    z = splitmix_np(seed, tick, index, 3)
    m = np.uint64(MASK21)
    return (
        (z >> np.uint64(43)).astype(np.float64) * U21,
        ((z >> np.uint64(22)) & m).astype(np.float64) * U21,
        ((z >> np.uint64(1)) & m).astype(np.float64) * U21,
    )


def uniform_np(seed: np.uint64, tick: int, index: np.ndarray, draw: int) -> np.ndarray:
    """:func:`~twolayer.arch.counter_rng.uniform` for an array of indices."""
    return (splitmix_np(seed, tick, index, draw) >> np.uint64(11)).astype(np.float64) * U53


# ---- the particle tracker -------------------------------------------------------------------


def _collide_reference(
    field: np.ndarray,
    model: np.ndarray,
    x: float,
    y: float,
    dx: float,
    dy: float,
    new_theta: float,
) -> tuple[float, float, bool]:
    """NumPy reference of the particles' collision rule (``particles._collide``): the ring's
    hits tested point by point."""
    ring = kernels.unpack_model(model).ring
    hx, hy = x + dx, y + dy
    c, s = math.cos(new_theta), math.sin(new_theta)
    hits = [
        (ox, oy) for ox, oy in ring if kernels.field_at(field, model[0], hx + ox, hy + oy) < 0.0
    ]
    if not hits:
        return hx, hy, False
    cos_sector = kernels.COS_SECTOR
    for ox, oy in hits:
        dot = (ox * c + oy * s) / math.hypot(ox, oy)
        if dot >= cos_sector or dot <= -cos_sector:
            return x, y, True
    sx = sum(h[0] for h in hits)
    sy = sum(h[1] for h in hits)
    norm = math.hypot(sx, sy)
    if norm > 0.0:
        nx, ny = sx / norm, sy / norm
        into = dx * nx + dy * ny
        if into > 0.0:
            tx, ty = dx - into * nx, dy - into * ny
            free = all(
                kernels.field_at(field, model[0], x + tx + ox, y + ty + oy) >= 0.0
                for ox, oy in ring
            )
            if free:
                return x + tx, y + ty, False
    return x, y, False


def pf_step_reference(
    pf: np.ndarray,
    meta: np.ndarray,
    seed: int,
    tick: int,
    left: int,
    right: int,
    ticks: int,
    o: int,
    pm: ParticleMap,
    params: np.ndarray,
    n_states: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """NumPy reference of :func:`twolayer.arch.particles.pf_step_nb`: returns (particles,
    meta, belief), new arrays (the belief is empty when ``o`` < 0: the kernel leaves it as
    it was)."""
    pf = np.array(pf, dtype=np.float64)
    meta = np.array(meta, dtype=np.float64)
    seed64 = np.uint64(seed)
    n = int(meta[_M_N])
    meta[_M_STEPPED] += n
    live = pf[:n]
    idx = np.arange(n)
    u0, u1, u2 = uniform3_np(seed64, tick, idx)
    half0 = (right - left) / 200.0
    fm = float(ticks)
    chord = fm if half0 == 0.0 else math.sin(fm * half0) / math.sin(half0)
    jitter = params[_P_JITTER] / math.sqrt(fm)
    half = fm * (half0 * (1.0 + params[_P_TURN] * (2.0 * u0 - 1.0)) + jitter * (2.0 * u2 - 1.0))
    theta = live[:, 2] + half
    d = (right + left) / 4.0 * (1.0 + params[_P_MOVE] * (2.0 * u1 - 1.0)) * chord
    k = ((theta + math.pi) * (_TRIG_N / (2.0 * math.pi)) + 0.5).astype(np.int64) & (_TRIG_N - 1)
    cos = _COS[k]
    sin = _SIN[k]
    finv = params[_P_FIELD_INV_RES]
    new_theta = np.array([kernels.wrap_angle(v) for v in theta + half])
    for i in range(n):
        if d[i] == 0.0:
            continue
        dx, dy = d[i] * cos[i], d[i] * sin[i]
        x0, y0 = live[i, 0], live[i, 1]
        if kernels.field_at(pm.field, finv, x0 + dx, y0 + dy) >= params[_P_RING]:
            live[i, 0], live[i, 1] = x0 + dx, y0 + dy
            continue
        x, y, old_heading = _collide_reference(pm.field, pm.model, x0, y0, dx, dy, new_theta[i])
        live[i, 0], live[i, 1] = x, y
        if old_heading:
            new_theta[i] = live[i, 2]
    live[:, 2] = new_theta
    if o < 0:
        pf[:n] = live
        return pf, meta, np.empty(0)
    table = pm.table
    n_h, n_y, n_x, _ = table.shape
    inv = params[_P_INV_RES]
    h = np.clip(((live[:, 2] + math.pi) * (n_h / (2.0 * math.pi))).astype(np.int64), 0, n_h - 1)
    j = np.minimum(np.where(live[:, 1] > 0, live[:, 1] * inv, 0).astype(np.int64), n_y - 1)
    i = np.minimum(np.where(live[:, 0] > 0, live[:, 0] * inv, 0).astype(np.int64), n_x - 1)
    q = table[h, j, i].astype(np.int64)
    lik = np.ones(n)
    for b in range(N_PSEUDO):
        lik = lik * params[(_P_LUT if (o >> b) & 1 else _P_LUT + 256) + q[:, b]]
    states = [kernels.state_of(pm.model, a, b, c) for a, b, c in live[:, :3]]
    # no particle at the goal while the episode runs
    w = np.where(np.array(states) == int(params[_P_GOAL]), 0.0, live[:, 3] * lik)
    total = float(sum(w.tolist()))  # the kernel's left-to-right order
    sq = float(sum((w * w).tolist()))
    slow, fast = meta[_M_SLOW], meta[_M_FAST]
    slow = total if slow == 0.0 else slow + params[_P_SLOW] * (total - slow)
    fast = total if fast == 0.0 else fast + params[_P_FAST] * (total - fast)
    meta[_M_SLOW], meta[_M_FAST] = slow, fast
    belief = np.zeros(n_states)
    if total > 0.0:
        for st, ww in zip(states, w, strict=True):
            if st >= 0:
                belief[st] += ww
        inv_t = 1.0 / total
        w = w * inv_t
        sq = sq * (inv_t * inv_t)
    else:
        w = np.full(n, 1.0 / n)
        for st in states:
            if st >= 0:
                belief[st] += 1.0 / n
        sq = 1.0 / n
    live[:, 3] = w
    mass = float(sum(belief.tolist()))
    belief = belief / mass if mass > 0.0 else np.full(n_states, 1.0 / n_states)
    ratio = fast / slow if slow > 0.0 else 1.0
    fresh_frac = max(0.0, 1.0 - ratio)
    meta[_M_SINCE] += 1.0
    resize = meta[_M_SINCE] >= _RESIZE_UPDATES and n > params[_P_NMIN]
    if sq * n > 2.0 or fresh_frac > _FRESH_TRIGGER or resize:
        meta[_M_SINCE] = 0.0
        meta[_M_STAMP] += 1.0
        nbx, nby = _bin_grid(pm.field, finv)
        occupied = len({_pose_bin(a, b, c, nbx, nby) for a, b, c in live[:, :3]})
        m = int(min(max(params[_P_PER_STATE] * occupied, params[_P_NMIN]), params[_P_NMAX]))
        fresh = min(max(int(params[_P_INJECT]), int(fresh_frac * m)), m // 2)
        keep = m - fresh
        u = float(uniform_np(seed64, tick, np.array([_RESAMPLE_INDEX]), 0)[0])
        picks = []
        c, jj = w[0], 0
        for k in range(keep):
            target = (k + u) / keep
            while c < target and jj < n - 1:
                jj += 1
                c += w[jj]
            picks.append(jj)
        new = pf.copy()
        new[:n] = live
        new[:keep, :3] = live[picks, :3]
        fidx = _INJECT_BASE + np.arange(fresh)
        n_free = pm.free_xy.shape[0]
        f = np.minimum((uniform_np(seed64, tick, fidx, 0) * n_free).astype(np.int64), n_free - 1)
        new[keep:m, 0:2] = pm.free_xy[f]
        new[keep:m, 2] = -math.pi + 2.0 * math.pi * uniform_np(seed64, tick, fidx, 1)
        new[:m, 3] = 1.0 / m
        pf = new
        meta[_M_N] = m
        if fresh > 0 and fresh_frac > 0.0:
            meta[_M_FAST] = slow
    else:
        pf[:n] = live
    return pf, meta, belief
