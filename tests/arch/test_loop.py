"""The compiled controller loop: against a plain-Python reference, seeds, learning, records."""

from __future__ import annotations

import numpy as np
import pytest

from twolayer.arch.behaviour_run import run_behaviour
from twolayer.arch.behaviours import Behaviour, hand_command
from twolayer.arch.coder import encode
from twolayer.arch.config import ControllerConfig, TrackerConfig
from twolayer.arch.loop import controller_records, run_episode
from twolayer.arch.observation_table import particle_map
from twolayer.arch.particles import init_particles, pack_params, stepped
from twolayer.arch.reference import pf_step_reference, tracker_step
from twolayer.arch.streams import Streams, sim_inputs
from twolayer.arch.tracker import TS_MOST_LIKELY, EventModel, reward_of
from twolayer.pomdp import POMDP
from twolayer.pomdp.solvers import make_solver
from twolayer.rl import QConfig, QTables, choose, discretise
from twolayer.rl.reference import q_trace_update
from twolayer.sim import kernels, load_map
from twolayer.sim.faults import Faults

CONFIG = ControllerConfig()


@pytest.fixture(scope="module")
def world():
    return load_map("default")


@pytest.fixture(scope="module")
def event_model(world) -> EventModel:
    """A quick event model estimated from one run of each behaviour from every state."""
    n_s = world.n_states
    counts = np.full((3, n_s, n_s), 0.01)
    ticks = np.zeros((3, n_s))
    ones = np.ones((4, n_s))
    seen = np.full(n_s, 2.0)
    seeds = np.random.SeedSequence(7).spawn(3 * n_s)
    for s in range(n_s):
        for a in range(3):
            rng = np.random.default_rng(seeds[3 * s + a])
            run = run_behaviour(
                world, None, a, CONFIG.hand, CONFIG.coder, world.sample_pose(s, rng), 300, rng
            )
            counts[a, s, run.end_state if run.end_state >= 0 else s] += 1
            ticks[a, s] = run.ticks
            own = run.bits if run.timed_out else run.bits[:-1]
            ones[:, s] += own.sum(axis=0)
            seen[s] += len(own)
    T = counts / counts.sum(axis=2, keepdims=True)
    return EventModel(
        T=T, dwell=np.maximum(ticks, 1.0), sensor_p=ones / seen, goal=world.goal_state
    )


@pytest.fixture(scope="module")
def policy(event_model):
    """QMDP alpha vectors of the event model with the documented rewards."""
    n_s, g = event_model.n_states, event_model.goal
    T = event_model.T.copy()
    T[:, g, :] = 0.0
    T[:, g, g] = 1.0
    R = -1.0 + 10.0 * T[:, :, g]
    R[:, g] = 0.0
    O = np.broadcast_to(event_model.likelihood.T[None], (3, n_s, 16)).copy()
    model = POMDP.from_arrays(T=T, O=O, R=R, discount=0.95)
    sol = make_solver("qmdp").solve(model)
    return np.asarray(sol.policy.vectors), np.asarray(sol.policy.actions)


def _reference_episode(
    world, event_model, vectors, actions, tables, config, pose, rng, n, faults=None
):
    """The loop of twolayer.arch.loop in plain Python/NumPy (same random streams): the
    per-tick rows, and the particles the tracker stepped (0 without particles)."""
    field, model = sim_inputs(world, faults or kernels_faults(), config.noise)
    streams = Streams(rng, 50)
    sim = np.zeros(kernels.STATE_SIZE)
    sim[:3] = pose
    streams.ensure()
    kernels.sense(field, model, sim, streams.rand, 0)
    streams.t = 1
    readings = sim[kernels.S_READ : kernels.S_READ + 8]
    n_s = event_model.n_states
    b = np.full(n_s, 1.0 / n_s)
    if config.start_confidence > 0:
        b = np.full(n_s, (1.0 - config.start_confidence) / (n_s - 1))
        b[int(sim[kernels.S_STATE])] = config.start_confidence
    tcfg = config.tracker
    from twolayer.arch.tracker import tracker_arrays

    _, lik = tracker_arrays(event_model, tcfg)
    o = encode(readings, config.coder)
    particles = tcfg.kind == "particles"
    if particles:
        pm = particle_map(world, config.coder, noise=config.noise)
        params = pack_params(pm, tcfg, event_model.goal)
        seed = int(streams.pf_seed)
        pf, meta = init_particles(pm, b, tcfg.particles, seed)
        pf, meta, b = pf_step_reference(pf, meta, seed, 1, 0, 0, 1, o, pm, params, n_s)
        pend, pl, pr, po = 0, 0, 0, o
    else:
        b = b * lik[o]
        b /= b.sum()
    ts = np.array([float(o), 0.0, float(np.argmax(b)), 0.0])
    alpha_t = np.ascontiguousarray(np.asarray(vectors, dtype=float).T)
    beh = int(actions[np.argmax(b @ alpha_t)])
    qc = tables.config if tables is not None else None
    if tables is not None:
        qs = discretise(readings, qc.bins)
        qa = choose(tables.q[beh, qs], streams.first, qc.epsilon)
    out = []
    trace: list[list[float]] = []
    hand = config.hand
    over = 0
    # the reward's confirmation: confirmed state, candidate, ticks held, behaviour when the
    # confirmed state was left, and the stashed (state row, action, next row, trace)
    confirm = tcfg.confirm_ticks
    conf, cand, held, pbeh = int(ts[TS_MOST_LIKELY]), -1, 0, -1
    stashed = None
    runs_on = tables is None or config.rl_run_on
    for _ in range(n):
        streams.ensure()
        qa_used = qa if tables is not None else -1
        if tables is not None:
            left, right = qc.actions[qa]
        else:
            left, right = hand_command(beh, readings, config.hand)
        kernels.step(field, model, sim, left, right, streams.rand, streams.t)
        o = encode(readings, config.coder)
        old_ml = int(ts[TS_MOST_LIKELY])
        if particles:
            key = 2 * len(out) + 2
            # the encoders' speeds: the commands after the motor faults
            left, right = int(sim[kernels.S_WHEEL]), int(sim[kernels.S_WHEEL + 1])
            if pend > 0 and (int(left), int(right)) != (pl, pr):
                pf, meta, b = pf_step_reference(
                    pf, meta, seed, key, pl, pr, pend, po, pm, params, n_s
                )
                pend = 0
            pl, pr = int(left), int(right)
            pend += 1
            if pend >= tcfg.update_ticks or o != po:
                pf, meta, b = pf_step_reference(
                    pf, meta, seed, key + 1, pl, pr, pend, o, pm, params, n_s
                )
                pend = 0
            po = o
            new_ml = int(np.argmax(b))
            ts[TS_MOST_LIKELY] = new_ml
            reward = reward_of(event_model.expected, beh, old_ml, new_ml)
        else:
            h0 = np.zeros((3, n_s)) if over > 0 and runs_on else None
            b, reward = tracker_step(b, event_model, beh, o, tcfg, ts, hazard=h0)
        changed = int(ts[TS_MOST_LIKELY]) != old_ml
        stash_now = False
        if confirm > 0:
            ml = int(ts[TS_MOST_LIKELY])
            reward = 0
            if ml == conf:
                cand, stashed = -1, None
            else:
                if changed:
                    if cand < 0:
                        pbeh, stash_now = beh, tables is not None
                    cand, held = ml, 0
                else:
                    held += 1
                if held >= confirm:
                    reward = 1 if ml == event_model.expected[pbeh, conf] else -1
                    conf, cand = ml, -1
        replan = config.replan == "tick" or changed
        run_on = hand.forward_overshoot if beh == 0 else hand.turn_overshoot
        if runs_on and over > 0:
            over -= 1
            replan = over == 0
        elif runs_on and changed and run_on > 0:
            over = run_on
            replan = False
        new_beh = int(actions[np.argmax(b @ alpha_t)]) if replan else beh
        if tables is not None:
            sn = discretise(readings, qc.bins)
            if confirm > 0:
                if stash_now:
                    stashed = (qs, qa, sn, [list(e) for e in trace])
                    trace.clear()
                else:
                    q_trace_update(
                        tables.q[beh], qs, qa, -qc.step_cost, sn, qc.alpha, qc.gamma,
                        qc.trace_decay, False, qc.consistent, trace,
                    )  # fmt: skip
                if reward != 0 and stashed is not None:
                    ps, pa, psn, ptrace = stashed
                    q_trace_update(
                        tables.q[pbeh], ps, pa, float(reward), psn, qc.alpha, qc.gamma,
                        qc.trace_decay, qc.terminal_on_reward, qc.consistent, ptrace,
                    )  # fmt: skip
                    stashed = None
            else:
                r = float(reward) if reward != 0 else -qc.step_cost
                q_trace_update(
                    tables.q[beh], qs, qa, r, sn, qc.alpha, qc.gamma, qc.trace_decay,
                    reward != 0, qc.consistent, trace,
                )  # fmt: skip
            qs, qa = sn, choose(tables.q[new_beh, sn], streams.ctl[streams.t], qc.epsilon)
            if new_beh != beh or tables.q[new_beh, sn, qa] < np.max(tables.q[new_beh, sn]):
                trace.clear()
        out.append((int(sim[kernels.S_STATE]), int(ts[TS_MOST_LIKELY]), beh, reward, o, qa_used))
        beh = new_beh
        streams.t += 1
        if out[-1][0] == event_model.goal:
            break
    return np.array(out), stepped(meta) if particles else 0


def kernels_faults():
    from twolayer.sim.faults import Faults

    return Faults()


@pytest.mark.parametrize(
    ("low_level", "replan", "tracker", "learner"),
    [
        ("hand", "event", "event", "one-step"),
        ("rl", "event", "event", "one-step"),
        ("hand", "tick", "event", "one-step"),
        ("rl", "tick", "event", "one-step"),
        ("hand", "event", "particles", "one-step"),
        ("rl", "event", "particles", "one-step"),
        ("rl", "event", "particles", "traces"),
        ("hand", "event", "particles", "traces"),
        ("rl", "event", "particles", "traces+confirm"),
        ("rl", "event", "event", "traces+confirm"),
        ("hand", "event", "particles", "confirm"),
    ],
)
def test_compiled_loop_equals_the_python_reference(
    world, event_model, policy, low_level, replan, tracker, learner
) -> None:
    # "traces": eligibility traces and a step cost; "confirm": rewards confirmed 3 ticks on
    traces = learner.startswith("traces")
    config = ControllerConfig(
        replan=replan,
        tracker=TrackerConfig(kind=tracker, confirm_ticks=3 if "confirm" in learner else 0),
        start_confidence=0.0 if tracker == "event" else 0.9,
    )
    vectors, actions = policy
    # break exact ties between vectors (both sides pick the first of equals, but a sum in
    # another order may split a tie the other way)
    vectors = vectors + 1e-3 * np.arange(len(vectors))[:, None]
    pose = world.sample_pose(37, np.random.default_rng(0))
    # the traces variant learns with the consistent operator, the other with the standard one
    if traces:
        qc = QConfig(epsilon=0.2, trace_decay=0.9, step_cost=0.01, consistent=True)
    else:
        qc = QConfig(epsilon=0.2, consistent=False)
    tables = QTables.initial(qc) if low_level == "rl" else None
    ref_tables = tables.copy() if tables is not None else None
    n = 400
    # "traces" runs under the right motor's failure: the particles move by the encoders
    faults = Faults(actuator_delta=(0, 2)) if traces else None
    got = run_episode(
        world, faults, event_model, vectors, actions, low_level, tables, config,
        start_pose=pose, rng=np.random.default_rng(1), max_ticks=n, record=True,
    )  # fmt: skip
    want, want_stepped = _reference_episode(
        world, event_model, vectors, actions, ref_tables, config, pose,
        np.random.default_rng(1), n, faults,
    )  # fmt: skip
    assert got.ticks == len(want)
    cols = np.column_stack(
        [got.true_states, got.most_likely, got.behaviours, got.rewards, got.observations,
         got.actions]
    )  # fmt: skip
    bad = np.argwhere(cols != want)
    assert bad.size == 0, f"first mismatch (tick, column): {bad[:3].tolist()}"
    assert np.array_equal(got.true_states, want[:, 0])
    assert np.array_equal(got.most_likely, want[:, 1])
    assert np.array_equal(got.behaviours, want[:, 2])
    assert np.array_equal(got.rewards, want[:, 3])
    assert np.array_equal(got.observations, want[:, 4])
    assert got.hits == int(np.sum(want[:, 0] == want[:, 1]))
    assert got.rewarded == int(np.sum(want[:, 3] != 0))
    # the tracker's work: the particles its updates stepped, counted alike
    assert got.particle_updates == want_stepped
    if tracker == "particles":
        assert got.particle_updates >= got.ticks * TrackerConfig().particles_min // 4
    else:
        assert got.particle_updates == 0
    if tables is not None:
        assert np.allclose(tables.q, ref_tables.q)
        assert not np.array_equal(tables.q, QTables.initial(qc).q)


def test_same_seed_gives_the_same_episode_and_another_seed_another(world, event_model, policy):
    vectors, actions = policy
    pose = world.sample_pose(20, np.random.default_rng(3))

    def run(seed):
        tables = QTables.initial()
        r = run_episode(
            world, None, event_model, vectors, actions, "rl", tables, CONFIG,
            start_pose=pose, rng=np.random.default_rng(seed), max_ticks=600, record=True,
        )  # fmt: skip
        return r, tables

    (a, qa), (b, qb), (c, _) = run(5), run(5), run(6)
    assert a.ticks == b.ticks and np.array_equal(a.poses, b.poses)
    assert np.array_equal(a.actions, b.actions) and np.array_equal(qa.q, qb.q)
    assert not np.array_equal(a.poses[: min(a.ticks, c.ticks)], c.poses[: min(a.ticks, c.ticks)])


def test_learning_changes_only_the_active_modules_table(world, event_model) -> None:
    # a policy that always asks for a left turn: only module 1 acts and learns
    vectors = np.zeros((1, world.n_states))
    actions = np.array([Behaviour.LEFT])
    tables = QTables.initial(QConfig(epsilon=0.5))
    before = tables.q.copy()
    r = run_episode(
        world, None, event_model, vectors, actions, "rl", tables, CONFIG,
        start_pose=world.sample_pose(21, np.random.default_rng(4)),
        rng=np.random.default_rng(4), max_ticks=800, record=True,
    )  # fmt: skip
    assert np.all(r.behaviours == Behaviour.LEFT)
    assert np.array_equal(tables.q[0], before[0]) and np.array_equal(tables.q[2], before[2])
    assert not np.array_equal(tables.q[1], before[1])


def test_without_learning_the_tables_stay_as_they_were(world, event_model, policy) -> None:
    vectors, actions = policy
    tables = QTables.initial()
    before = tables.q.copy()
    run_episode(
        world, None, event_model, vectors, actions, "rl", tables, CONFIG,
        start_pose=world.sample_pose(30, np.random.default_rng(5)),
        rng=np.random.default_rng(5), max_ticks=500, learn=False,
    )  # fmt: skip
    assert np.array_equal(tables.q, before)


def test_hand_coded_controller_reaches_the_goal_from_a_nearby_start(world, event_model, policy):
    # position 2 (west of the goal's cell 3) facing east: one forward event away from state 13
    vectors, actions = policy
    known = np.full(world.n_states, 1e-3)
    known[9] = 1.0
    reached = []
    for seed in range(4):
        rng = np.random.default_rng(seed)
        r = run_episode(
            world, None, event_model, vectors, actions, "hand", None, CONFIG,
            start_pose=world.sample_pose(9, rng), rng=rng, max_ticks=1500, initial_belief=known,
        )  # fmt: skip
        reached.append(r.reached_goal)
        assert r.final_state == 13 or not r.reached_goal
    assert sum(reached) >= 3


def test_records_are_the_events_of_the_same_episode(world, event_model, policy) -> None:
    vectors, actions = policy
    pose = world.sample_pose(41, np.random.default_rng(8))
    full = run_episode(
        world, None, event_model, vectors, actions, "hand", None, CONFIG,
        start_pose=pose, rng=np.random.default_rng(9), max_ticks=700, record=True,
    )  # fmt: skip
    stream = controller_records(
        world, None, event_model, vectors, actions, "hand", None, CONFIG,
        start_pose=pose, rng=np.random.default_rng(9), max_ticks=700,
    )  # fmt: skip
    records = list(stream)
    assert records[-1].kind.end and records[-1].tick == full.ticks
    assert records[-1].reached_goal == full.reached_goal
    ml_changes = np.flatnonzero(np.diff(full.most_likely) != 0) + 2  # ticks (1-based)
    rec_ticks = {r.tick for r in records if r.kind.most_likely_changed}
    assert set(ml_changes.tolist()) <= rec_ticks | {records[-1].tick}
    for rec in records[:-1]:
        t = rec.tick - 1
        assert rec.true_state == full.true_states[t] and rec.most_likely == full.most_likely[t]
        assert rec.reward == full.rewards[t] and rec.belief.sum() == pytest.approx(1.0)


def test_tracker_localises_on_fault_free_runs(world, event_model, policy) -> None:
    """The issue's target: the most-likely state is the true state on ≥ 80 % of the ticks of
    fault-free hand-coded runs that start with a known state (the particle tracker)."""
    vectors, actions = policy
    hits = ticks = 0
    for s in (8, 9, 10, 12):
        rng = np.random.default_rng(100 + s)
        known = np.full(world.n_states, 1e-3)
        known[s] = 1.0
        r = run_episode(
            world, None, event_model, vectors, actions, "hand", None, CONFIG,
            start_pose=world.sample_pose(s, rng), rng=rng, max_ticks=300, initial_belief=known,
        )  # fmt: skip
        hits += r.hits
        ticks += r.ticks
    assert hits / ticks >= 0.8


def test_inconsistent_inputs_are_input_errors(world, event_model, policy) -> None:
    from twolayer.errors import InputError

    vectors, actions = policy
    pose = world.sample_pose(0, np.random.default_rng(0))
    rng = np.random.default_rng(0)
    with pytest.raises(InputError, match="low_level"):
        run_episode(world, None, event_model, vectors, actions, "neural", None,
                    start_pose=pose, rng=rng)  # fmt: skip
    with pytest.raises(InputError, match="Q-tables"):
        run_episode(world, None, event_model, vectors, actions, "rl", None,
                    start_pose=pose, rng=rng)  # fmt: skip
    with pytest.raises(InputError, match="policy vectors"):
        run_episode(world, None, event_model, vectors[:, :5], actions, "hand", None,
                    start_pose=pose, rng=rng)  # fmt: skip
    with pytest.raises(InputError, match="free pose"):
        run_episode(world, None, event_model, vectors, actions, "hand", None,
                    start_pose=(1.0, 1.0, 0.0), rng=rng)  # fmt: skip


def test_the_planner_switches_behaviour_only_when_the_most_likely_state_changes(
    world, event_model, policy
) -> None:
    vectors, actions = policy
    rng = np.random.default_rng(12)
    from twolayer.arch.config import HandCodedConfig

    no_overshoot = HandCodedConfig(turn_overshoot=0, forward_overshoot=0)
    r = run_episode(
        world, None, event_model, vectors, actions, "hand", None,
        ControllerConfig(hand=no_overshoot),
        start_pose=world.sample_pose(44, rng), rng=rng, max_ticks=1500, record=True,
    )  # fmt: skip
    switches = np.flatnonzero(np.diff(r.behaviours) != 0)  # behaviour of tick t+1 ≠ tick t
    ml_changed = np.flatnonzero(np.diff(r.most_likely) != 0) + 1  # ticks whose ML is new
    assert switches.size > 0
    assert set(switches.tolist()) <= set(ml_changed.tolist()) | {0}


def test_with_overshoot_the_planner_switches_a_fixed_number_of_ticks_after_a_change(
    world, event_model, policy
) -> None:
    vectors, actions = policy
    hand = ControllerConfig().hand
    assert hand.turn_overshoot > 0 and hand.forward_overshoot > 0
    rng = np.random.default_rng(12)
    r = run_episode(
        world, None, event_model, vectors, actions, "hand", None, ControllerConfig(),
        start_pose=world.sample_pose(44, rng), rng=rng, max_ticks=1500, record=True,
    )  # fmt: skip
    switches = np.flatnonzero(np.diff(r.behaviours) != 0)
    ml_changed = set((np.flatnonzero(np.diff(r.most_likely) != 0) + 1).tolist())
    assert switches.size > 0
    for i in switches:
        over = (
            hand.forward_overshoot if r.behaviours[i] == Behaviour.FORWARD else hand.turn_overshoot
        )
        assert i - over in ml_changed, i


def test_with_quarter_turns_the_planner_never_cuts_a_turn_short(world, event_model, policy):
    from twolayer.arch.config import HandCodedConfig

    hand = HandCodedConfig(turn_speed=10, quarter_turns=True)
    config = ControllerConfig(hand=hand)
    vectors, actions = policy
    r = run_episode(
        world, None, event_model, vectors, actions, "hand", None, config,
        start_pose=world.sample_pose(26, np.random.default_rng(11)),
        rng=np.random.default_rng(11), max_ticks=800, record=True,
    )  # fmt: skip
    # split the behaviours into maximal runs; a run of a turn is whole quarter turns
    edges = np.flatnonzero(np.diff(r.behaviours) != 0) + 1
    runs = np.split(r.behaviours, edges)
    turns = [len(x) for x in runs[:-1] if x[0] != Behaviour.FORWARD]
    assert turns, "the episode made no turn"
    assert all(n % hand.turn_ticks == 0 for n in turns)


def test_the_reward_counts_are_those_of_the_per_tick_records(world, event_model, policy) -> None:
    vectors, actions = policy
    tables = QTables.initial(QConfig(epsilon=0.3))
    at_change = ControllerConfig(tracker=TrackerConfig(confirm_ticks=0))
    res = run_episode(
        world, None, event_model, vectors, actions, "rl", tables, at_change,
        start_pose=world.sample_pose(21, np.random.default_rng(2)),
        rng=np.random.default_rng(3), max_ticks=1500, record=True,
    )  # fmt: skip
    given = res.rewards != 0
    assert res.rewarded == int(given.sum()) > 0
    right = 0
    for t in range(1, res.ticks):
        if given[t]:
            expected = event_model.expected[res.behaviours[t], res.most_likely[t - 1]]
            right += int((res.rewards[t] == 1) == (res.true_states[t] == expected))
    first = int(given[0])
    assert right <= res.rewarded_right <= right + first
    assert 0 < res.rewarded_right <= res.rewarded


@pytest.mark.parametrize("low_level", ["hand", "rl"])
def test_a_confirmed_reward_comes_when_the_new_state_has_held_and_a_flicker_gets_none(
    world, event_model, policy, low_level
) -> None:
    vectors, actions = policy
    d = 4
    config = ControllerConfig(tracker=TrackerConfig(confirm_ticks=d))
    tables = QTables.initial(QConfig(epsilon=0.3)) if low_level == "rl" else None
    res = run_episode(
        world, None, event_model, vectors, actions, low_level, tables, config,
        start_pose=world.sample_pose(21, np.random.default_rng(2)),
        rng=np.random.default_rng(3), max_ticks=1500, record=True,
    )  # fmt: skip
    ml = res.most_likely
    ticks = np.flatnonzero(res.rewards)
    changes = int(np.sum(ml[1:] != ml[:-1]))
    assert 0 < len(ticks) <= changes
    if low_level == "rl":
        assert len(ticks) < changes  # exploring from fresh tables flickers: those get none
    assert res.rewarded == len(ticks)
    # confirmed state before each reward: the one of the reward before (or the start's)
    conf = int(ml[0]) if ml[0] == ml[min(d, len(ml) - 1)] else -1
    right = 0
    for t in ticks:
        assert t >= d + 1
        assert np.all(ml[t - d : t + 1] == ml[t]) and ml[t - d - 1] != ml[t]
        if conf >= 0:
            # the state left under the behaviour active when it was left
            left = t - d - 1
            while ml[left] != conf:
                left -= 1
            expected = event_model.expected[res.behaviours[left + 1], conf]
            assert res.rewards[t] == (1 if ml[t] == expected else -1)
            right += int((res.rewards[t] == 1) == (res.true_states[t] == expected))
        conf = int(ml[t])
    # right: +1 exactly when the true state is then the expected one (the first reward may
    # follow a start whose confirmed state the records do not show)
    assert right <= res.rewarded_right <= right + 1


@pytest.mark.parametrize("low_level", ["hand", "rl"])
def test_the_event_counts_are_the_most_likely_changes_of_the_records(
    world, event_model, policy, low_level
) -> None:
    from twolayer.arch.adapt import EventCounts
    from twolayer.arch.loop import _make_episode

    vectors, actions = policy
    n_s = world.n_states
    pose = world.sample_pose(21, np.random.default_rng(2))
    # only the transitions of a random support are counted; the others are dropped
    support = np.random.default_rng(4).random((3, n_s, n_s)) < 0.7
    counts = EventCounts.zeros(3, n_s, support)
    counts.counts[1, 2, 3] = 5  # the episode adds to what is there
    tables = QTables.initial(QConfig(epsilon=0.3)) if low_level == "rl" else None
    args = (world, None, event_model, vectors, actions, low_level)
    res = run_episode(
        *args, tables.copy() if tables else None, ControllerConfig(), start_pose=pose,
        rng=np.random.default_rng(3), max_ticks=1500, record=True, event_counts=counts,
    )  # fmt: skip
    ep = _make_episode(
        *args, tables.copy() if tables else None, ControllerConfig(), pose, 1500,
        np.random.default_rng(3), True, False, None,
    )  # fmt: skip
    want = EventCounts.zeros(3, n_s)
    want.counts[1, 2, 3] = 5
    dropped = 0
    last, seg = int(ep.ts[TS_MOST_LIKELY]), 0
    for t in range(res.ticks):
        seg += 1
        ml, beh = int(res.most_likely[t]), int(res.behaviours[t])
        if ml != last:
            if support[beh, last, ml]:
                want.counts[beh, last, ml] += 1
                want.runs[beh, last] += 1
                want.ticks[beh, last] += seg
            else:
                dropped += 1
            seg = 0
        elif t + 1 < res.ticks and res.behaviours[t + 1] != beh:
            seg = 0
        last = ml
    assert want.events > 3 and dropped > 0
    assert counts.n_dropped == dropped
    np.testing.assert_array_equal(counts.counts, want.counts)
    np.testing.assert_array_equal(counts.runs, want.runs)
    np.testing.assert_array_equal(counts.ticks, want.ticks)
    # counting changes nothing else
    plain = run_episode(
        *args, tables.copy() if tables else None, ControllerConfig(), start_pose=pose,
        rng=np.random.default_rng(3), max_ticks=1500, record=True,
    )  # fmt: skip
    np.testing.assert_array_equal(plain.most_likely, res.most_likely)
    assert plain.ticks == res.ticks


def test_event_counts_of_the_wrong_shape_are_an_input_error(world, event_model, policy) -> None:
    from twolayer.arch.adapt import EventCounts
    from twolayer.errors import InputError

    vectors, actions = policy
    with pytest.raises(InputError, match="event counts"):
        run_episode(
            world, None, event_model, vectors, actions, "hand", None,
            start_pose=world.sample_pose(21, np.random.default_rng(2)),
            rng=np.random.default_rng(3), max_ticks=10, event_counts=EventCounts.zeros(3, 5),
        )  # fmt: skip
