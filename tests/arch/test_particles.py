"""The map-based particle tracker: its generator, observation table, kernel and tracking."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twolayer.arch import counter_rng, observation_table, reference
from twolayer.arch import particles as P
from twolayer.arch.coder import bits, encode
from twolayer.arch.config import CoderConfig, TrackerConfig
from twolayer.errors import InputError
from twolayer.sim import Simulator, load_map
from twolayer.sim.faults import Faults

CODER = CoderConfig()
TRACKER = TrackerConfig()


@pytest.fixture(scope="module")
def world():
    return load_map("default")


@pytest.fixture(scope="module")
def pm(world) -> observation_table.ParticleMap:
    return observation_table.particle_map(world, CODER)


def test_the_counter_based_draws_are_uniform_and_the_same_in_numpy_and_numba() -> None:
    seed = np.uint64(12345)
    idx = np.arange(4000)
    ref = reference.uniform_np(seed, 7, idx, 1)
    got = np.array([counter_rng.uniform(seed, 7, int(i), 1) for i in idx[:200]])
    assert np.array_equal(got, ref[:200])
    assert np.all((ref >= 0.0) & (ref < 1.0))
    # mean of 4000 U(0, 1) draws: std 0.0046, so 5 std is 0.023
    assert abs(ref.mean() - 0.5) < 0.023
    other = reference.uniform_np(seed, 8, idx, 1)
    assert not np.array_equal(ref, other)


def test_the_table_gives_the_bits_of_the_noise_free_readings_at_most_poses(world, pm) -> None:
    rng = np.random.default_rng(1)
    sim = Simulator(world, rng=rng, noise=False)
    agree = 0
    n = 300
    for _ in range(n):
        pose = world.sample_pose(int(rng.integers(world.n_states)), rng)
        sim.reset(pose)
        want = bits(sim.readings(), CODER).astype(int)
        x, y, th = pose
        h = P._heading_bin(th, pm.n_headings)
        j = min(int(y / pm.resolution_mm), pm.table.shape[1] - 1)
        i = min(int(x / pm.resolution_mm), pm.table.shape[2] - 1)
        agree += int(np.array_equal((pm.table[h, j, i] > 127).astype(int), want))
    # the table is binned (4 mm, 5°): poses near a threshold may differ from their bin centre
    assert agree >= 0.85 * n


def test_the_table_sees_a_wall_ahead_and_nothing_in_the_open() -> None:
    empty = load_map("empty")
    pm = observation_table.particle_map(empty, CODER)
    res = pm.resolution_mm
    h_east = P._heading_bin(0.0, pm.n_headings)
    centre = pm.table[h_east, int(500 / res), int(500 / res)]
    assert np.all(centre == 0)
    # facing east 40 mm from the east wall's inner face (x = 990 − 10 border): front bit set
    x = 1000.0 - 10.0 - 24.5 - 15.0
    near = pm.table[h_east, int(500 / res), int(x / res)]
    assert near[1] == 255 and near[3] == 0
    assert near[0] == near[2]  # the diagonal sensors see it alike


def test_noise_spreads_the_bit_probability_near_the_threshold(world) -> None:
    a = observation_table._p_at_least(240.0, 250.0, 0.9, 0.2, True)
    assert 0.0 < a < 1.0
    assert a == pytest.approx((1.1 - 250.0 / 240.0) / 0.2)
    assert observation_table._p_at_least(240.0, 250.0, 0.9, 0.2, False) == 0.0
    assert (
        observation_table._p_at_least(3.0, 250.0, 0.9, 0.2, True) == 0.0
    )  # background noise is < 7
    # the mean of two sensors: symmetric around the threshold
    m = observation_table._p_pair(250.0, 250.0, 1, 250.0, 0.9, 0.2, True)
    assert m == pytest.approx(0.5, abs=0.02)


def test_particles_start_in_the_believed_state(pm, world) -> None:
    b = np.zeros(world.n_states)
    b[22] = 1.0
    pf, meta = P.init_particles(pm, b, 300, seed=3)
    assert int(meta[0]) == 300
    states = {world.state_of(*p[:3]) for p in pf[:300]}
    assert states == {22}
    assert np.allclose(pf[:300, 3], 1.0 / 300)


def _run_both(pm, world, ticks: int, commands, observations, goal: int = -1):
    params = P.pack_params(pm, TRACKER, goal)
    b = np.full(world.n_states, 1.0 / world.n_states)
    pf, meta = P.init_particles(pm, b, TRACKER.particles, seed=11)
    ref_pf, ref_meta = pf.copy(), meta.copy()
    scratch = np.zeros_like(pf)
    stamps = np.zeros(P.n_bins(pm), dtype=np.int64)
    belief = np.zeros(world.n_states)
    counts = []
    steps = 0
    for t in range(ticks):
        left, right = commands[t]
        o = observations[t]
        steps += int(meta[0])  # each call steps the particles live when it starts
        P.pf_step_nb(
            pf, meta, np.uint64(11), t + 1, left, right, 1 + t % 3, o, pm.table, params, pm.field,
            pm.model, pm.cells, pm.free_xy, scratch, stamps, belief,
        )  # fmt: skip
        ref_pf, ref_meta, ref_b = reference.pf_step_reference(
            ref_pf, ref_meta, 11, t + 1, left, right, 1 + t % 3, o, pm, params, world.n_states
        )
        n = int(meta[0])
        assert int(ref_meta[0]) == n, t
        assert np.array_equal(pf[:n], ref_pf[:n]), t
        assert np.array_equal(meta, ref_meta), t
        assert P.stepped(meta) == steps, t
        if o >= 0:
            assert np.array_equal(belief, ref_b), t
            if goal >= 0:
                assert belief[goal] == 0.0, t
        counts.append(n)
    return counts


def test_the_compiled_step_equals_the_numpy_reference(pm, world) -> None:
    rng = np.random.default_rng(5)
    commands = [(8, 8) if t % 9 else (4, -4) for t in range(60)]
    observations = [int(rng.integers(16)) if t % 5 == 0 else 2 for t in range(60)]
    observations[7] = observations[8] = -1  # motion only
    counts = _run_both(pm, world, 60, commands, observations)
    # the test covers resamplings that change the count
    assert len(set(counts)) > 2


def test_while_the_episode_runs_no_particle_weighs_in_the_goal_state(pm, world) -> None:
    # the uniform start puts particles in every state, the goal's too: each correction
    # gives those weight 0, and the kernel still equals its reference
    rng = np.random.default_rng(6)
    commands = [(8, 8) if t % 7 else (-4, 4) for t in range(30)]
    observations = [int(rng.integers(16)) for _ in range(30)]
    _run_both(pm, world, 30, commands, observations, goal=world.goal_state)


def test_particles_started_at_the_pose_follow_a_simulated_robot(world, pm) -> None:
    rng = np.random.default_rng(3)
    sim = Simulator(world, rng=rng)
    pose = world.sample_pose(9, rng)
    sim.reset(pose)
    params = P.pack_params(pm, TRACKER)
    b = np.full(world.n_states, 0.01 / (world.n_states - 1))
    b[world.state_of(*pose)] = 0.99
    pf, meta = P.init_particles(pm, b, TRACKER.particles, seed=5)
    scratch = np.zeros_like(pf)
    stamps = np.zeros(P.n_bins(pm), dtype=np.int64)
    belief = np.zeros(world.n_states)
    hits = 0
    ticks = 600
    for t in range(ticks):
        r = sim.readings()
        if max(r[1:5]) > 600:
            left, right = 4, -4
        elif (t // 50) % 4 == 3:
            left, right = -4, 4
        else:
            left, right = 8, 8
        sim.step(left, right)
        o = encode(sim.readings(), CODER)
        P.pf_step_nb(
            pf, meta, np.uint64(5), t + 2, left, right, 1, o, pm.table, params, pm.field,
            pm.model, pm.cells, pm.free_xy, scratch, stamps, belief,
        )  # fmt: skip
        hits += int(np.argmax(belief)) == world.state_of(*sim.pose)
    assert hits / ticks >= 0.8
    # a sharp belief keeps few particles
    assert int(meta[0]) <= 4 * TRACKER.particles_min


def test_bad_tracker_settings_are_input_errors() -> None:
    with pytest.raises(InputError, match="kind"):
        TrackerConfig(kind="kalman")
    with pytest.raises(InputError, match="particles_min"):
        TrackerConfig(particles=10, particles_min=20)
    with pytest.raises(InputError, match="bit_floor"):
        TrackerConfig(bit_floor=0.5)
    with pytest.raises(InputError, match="move_noise"):
        TrackerConfig(move_noise=math.inf)


def _ring_hits_brute(pm, x: float, y: float) -> np.ndarray:
    """(96,) whether each ring point of a robot centred at (x, y) [mm] hits, point by point."""
    ring = P.kernels.unpack_model(pm.model).ring
    inv = pm.model[P.kernels.M_INV_RES]
    return np.array([P.kernels.field_at(pm.field, inv, x + ox, y + oy) < 0.0 for ox, oy in ring])


def test_the_ring_table_lists_every_point_that_can_hit_and_flags_the_sure_ones(pm) -> None:
    rng = np.random.default_rng(4)
    cells = pm.cells
    ny, nx = pm.field.shape
    n_cells = ny * nx
    res = 1.0 / pm.model[P.kernels.M_INV_RES]
    offsets = cells[: n_cells + 1]
    assert offsets[0] == n_cells + 1 and offsets[-1] == len(cells)
    assert np.all(np.diff(offsets) >= 0)
    checked = maybe_hit = maybe_free = 0
    near = np.flatnonzero(np.diff(offsets) > 0)
    for c in [*rng.choice(near, 400, replace=False).tolist(), 0, n_cells - 1]:
        entries = cells[offsets[c] : offsets[c + 1]]
        points = entries >> 1
        assert np.all(np.diff(points) > 0)  # in ring order, each once
        sure = points[(entries & observation_table.RING_SURE) == 1]
        j, i = divmod(c, nx)
        # the cell's corners (the largest coordinates just inside it) and random points in it
        top = (float(np.nextafter((i + 1) * res, 0.0)), float(np.nextafter((j + 1) * res, 0.0)))
        inside = [((i + u) * res, (j + v) * res) for u, v in rng.uniform(0.0, 1.0, (8, 2))]
        for x, y in [(i * res, j * res), top, *inside]:
            assert P._cell_of(pm.field, pm.model[0], x, y) == c
            hits = np.flatnonzero(_ring_hits_brute(pm, x, y))
            assert set(hits) <= set(points.tolist())
            assert set(sure.tolist()) <= set(hits)
            maybe = np.setdiff1d(points, sure)
            maybe_hit += len(np.intersect1d(maybe, hits))
            maybe_free += len(np.setdiff1d(maybe, hits))
            checked += 1
    # the sample covers maybe points on both sides
    assert checked > 3000 and maybe_hit > 100 and maybe_free > 100
    # a cell without entries: the ring is clear wherever the centre lies in it
    empty = np.flatnonzero(np.diff(offsets) == 0)
    for c in rng.choice(empty, 200, replace=False):
        j, i = divmod(int(c), nx)
        x, y = (i + rng.uniform()) * res, (j + rng.uniform()) * res
        assert not _ring_hits_brute(pm, x, y).any()


def test_the_ring_tables_ring_test_equals_the_simulators(pm) -> None:
    rng = np.random.default_rng(9)
    free = pm.free_xy
    clear = 0
    points = free[rng.integers(len(free), size=4000)] + rng.uniform(-40.0, 40.0, (4000, 2))
    extra = [(-3.0, 100.0), (100.0, 1e4), (float("nan"), 50.0)]  # off the grid
    for x, y in list(points) + extra:
        got = P._ring_clear(pm.field, pm.model, pm.cells, x, y)
        assert got == P.kernels.ring_clear(pm.field, pm.model, x, y)
        assert got == (not _ring_hits_brute(pm, x, y).any()) or math.isnan(x)
        clear += got
    assert 1000 < clear < 3500


def test_the_compiled_collision_rule_equals_the_numpy_reference(pm) -> None:
    rng = np.random.default_rng(11)
    free = pm.free_xy
    checked = blocked = off_grid = 0
    for t in range(6000):
        x, y = free[int(rng.integers(len(free)))] + rng.uniform(-10.0, 10.0, 2)
        if P.kernels.field_at(pm.field, pm.model[0], x, y) < 0.0:
            continue
        d = rng.uniform(2.0, 12.0) if t % 50 else 1e3  # some moves end off the grid
        heading = rng.uniform(-math.pi, math.pi)
        dx, dy = d * math.cos(heading), d * math.sin(heading)
        new_theta = heading + rng.uniform(-0.3, 0.3)
        got = P._collide(pm.field, pm.model, pm.cells, x, y, dx, dy, new_theta)
        want = reference._collide_reference(pm.field, pm.model, x, y, dx, dy, new_theta)
        assert got == want  # bit for bit
        checked += 1
        blocked += (got[0], got[1]) != (x + dx, y + dy)
        off_grid += P._cell_of(pm.field, pm.model[0], x + dx, y + dy) < 0
    # the sample covers free moves, end hits, slides and centres off the grid
    assert checked > 4000 and blocked > 200 and off_grid > 10


def _tracked_fraction(world, pm, starts, ticks, faults, command, odometry) -> float:
    """Fraction of ticks on which the particles' most-likely state is the simulated robot's:
    ``command(t, readings, rng)`` drives it, ``odometry(sim, left, right)`` is what the
    particles move by."""
    rng = np.random.default_rng(sum(starts))
    params = P.pack_params(pm, TRACKER)
    hits = total = 0
    for start in starts:
        sim = Simulator(world, rng=rng, faults=faults)
        pose = world.sample_pose(start, rng)
        sim.reset(pose)
        b = np.full(world.n_states, 0.01 / (world.n_states - 1))
        b[world.state_of(*pose)] = 0.99
        pf, meta = P.init_particles(pm, b, TRACKER.particles, seed=start)
        scratch = np.zeros_like(pf)
        stamps = np.zeros(P.n_bins(pm), dtype=np.int64)
        belief = np.zeros(world.n_states)
        left = right = 0
        for t in range(ticks):
            left, right = command(t, sim.readings(), rng, (left, right))
            sim.step(left, right)
            o = encode(sim.readings(), CODER)
            ml, mr = odometry(sim, left, right)
            P.pf_step_nb(
                pf, meta, np.uint64(start), t + 2, ml, mr, 1, o, pm.table, params,
                pm.field, pm.model, pm.cells, pm.free_xy, scratch, stamps, belief,
            )  # fmt: skip
            hits += int(np.argmax(belief)) == world.state_of(*sim.pose)
            total += 1
    return hits / total


_ACTIONS = ((8, 8), (5, 8), (8, 5), (-4, 4), (4, -4))


def _random_every_12(t, readings, rng, last):
    # no wall avoidance: a new random command every 12 ticks
    return _ACTIONS[int(rng.integers(len(_ACTIONS)))] if t % 12 == 0 else last


def _bump_turn(t, readings, rng, last):
    return (4, -4) if max(readings[1:5]) > 600 else (8, 8)


def _commands(sim, left, right):
    return left, right


def _encoders(sim, left, right):
    return sim.encoder_speeds


def test_particles_follow_a_robot_that_drives_into_walls_and_slides_along_them(world, pm) -> None:
    tracked = _tracked_fraction(world, pm, (5, 22, 41, 58), 500, None, _random_every_12, _commands)
    assert tracked >= 0.75


def test_particles_moved_by_the_encoders_follow_a_robot_whose_right_motor_fails(world, pm) -> None:
    failing = Faults(actuator_delta=(0, 2))
    starts = (9, 26, 44)
    by_encoders = _tracked_fraction(world, pm, starts, 400, failing, _bump_turn, _encoders)
    by_commands = _tracked_fraction(world, pm, starts, 400, failing, _bump_turn, _commands)
    assert by_encoders >= 0.8
    assert by_encoders > by_commands + 0.1
