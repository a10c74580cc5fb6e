"""Tabular Q-learning: the update by hand, ε-greedy statistics, compiled == NumPy, tables."""

from __future__ import annotations

import numpy as np
import pytest

from twolayer.errors import InputError
from twolayer.rl import QConfig, QTables, choose, choose_nb, q_update, q_update_nb


@pytest.mark.parametrize("update", [q_update, q_update_nb])
def test_q_update_moves_the_entry_toward_reward_plus_discounted_best_next_value(update) -> None:
    table = np.zeros((3, 2))
    table[2] = (2.0, -1.0)
    delta = update(table, 0, 1, 1.0, 2, 0.5, 0.9, False)
    # target = 1 + 0.9 · max(2, −1) = 2.8; Q ← 0 + 0.5 · 2.8
    assert delta == pytest.approx(2.8)
    assert table[0, 1] == pytest.approx(1.4)
    assert table[0, 0] == 0.0 and np.array_equal(table[2], [2.0, -1.0])


@pytest.mark.parametrize("update", [q_update, q_update_nb])
def test_terminal_update_ignores_the_next_state(update) -> None:
    table = np.zeros((2, 2))
    table[1] = 10.0
    update(table, 0, 0, -1.0, 1, 0.25, 0.99, True)
    assert table[0, 0] == pytest.approx(-0.25)


def test_compiled_update_equals_the_numpy_reference_on_random_tables() -> None:
    rng = np.random.default_rng(0)
    for _ in range(200):
        a = rng.normal(size=(6, 4))
        b = a.copy()
        s, act, sn = int(rng.integers(6)), int(rng.integers(4)), int(rng.integers(6))
        r, alpha, gamma = float(rng.normal()), float(rng.uniform(0.01, 1)), float(rng.uniform())
        term = bool(rng.integers(2))
        d1 = q_update(a, s, act, r, sn, alpha, gamma, term)
        d2 = q_update_nb(b, s, act, r, sn, alpha, gamma, term)
        assert d1 == d2
        assert np.array_equal(a, b)


def test_compiled_choice_equals_the_numpy_reference() -> None:
    rng = np.random.default_rng(1)
    for _ in range(500):
        row = rng.integers(-2, 3, size=5).astype(float)  # ties are frequent
        u, eps = float(rng.uniform()), float(rng.choice([0.0, 0.1, 0.5, 1.0]))
        assert choose(row, u, eps) == choose_nb(row, u, eps)


def test_greedy_choice_takes_the_lowest_index_among_equal_values() -> None:
    assert choose_nb(np.array([0.0, 3.0, 3.0, 1.0]), 0.99, 0.1) == 1


def test_epsilon_greedy_frequencies_match_epsilon() -> None:
    row = np.array([0.0, 0.0, 5.0, 0.0, 0.0])
    eps = 0.3
    u = np.random.default_rng(2).random(40_000)
    counts = np.bincount([choose_nb(row, float(x), eps) for x in u], minlength=5) / u.size
    expected = np.full(5, eps / 5)
    expected[2] += 1 - eps
    # binomial standard error ≤ 0.0025 here; 4 sigma
    assert np.allclose(counts, expected, atol=0.01)


def test_fresh_tables_prefer_no_action() -> None:
    config = QConfig(q_init=1.0)
    tables = QTables.initial(config)
    assert tables.q.shape == (3, config.n_rows, config.n_actions)
    assert np.all(tables.q == 1.0)


def test_tables_survive_a_save_load_round_trip(tmp_path) -> None:
    config = QConfig(actions=((5, 5), (-3, 3)), bins=(100.0,), alpha=0.3, epsilon=0.2)
    tables = QTables.initial(config)
    tables.q[:] = np.random.default_rng(3).normal(size=tables.q.shape)
    path = tmp_path / "q.npz"
    tables.save(path)
    back = QTables.load(path)
    assert back.config == config
    assert np.array_equal(back.q, tables.q)


def test_loading_a_file_that_is_not_a_table_archive_names_the_file(tmp_path) -> None:
    bad = tmp_path / "bad.npz"
    np.savez(bad, x=np.zeros(3))
    with pytest.raises(InputError, match=r"bad\.npz.*has no array 'actions'"):
        QTables.load(bad)
    with pytest.raises(InputError, match="no such"):
        QTables.load(tmp_path / "absent.npz")
    garbage = tmp_path / "garbage.npz"
    garbage.write_text("not a zip")
    with pytest.raises(InputError, match=r"garbage\.npz"):
        QTables.load(garbage)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"alpha": 0.0},
        {"gamma": 1.5},
        {"epsilon": -0.1},
        {"actions": ((11, 0),)},
        {"actions": ()},
        {"bins": (5.0, 5.0)},
        {"trace_decay": 1.0},
        {"step_cost": -0.1},
    ],
)
def test_bad_configuration_is_an_input_error(kwargs) -> None:
    with pytest.raises(InputError):
        QConfig(**kwargs)


def test_tables_of_the_wrong_shape_are_rejected() -> None:
    with pytest.raises(InputError, match="shape"):
        QTables(np.zeros((3, 2, 2)), QConfig())


def _trace_arrays() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    from twolayer.rl.qlearning import TRACE_SIZE

    z = np.zeros(TRACE_SIZE, dtype=np.int64)
    return z.copy(), z.copy(), np.zeros(TRACE_SIZE), np.zeros(1, dtype=np.int64)


def test_trace_update_without_decay_is_the_one_step_update() -> None:
    from twolayer.rl.qlearning import q_trace_update_nb

    rng = np.random.default_rng(3)
    a_tab = rng.normal(size=(30, 5))
    b_tab = a_tab.copy()
    tr = _trace_arrays()
    for _ in range(500):
        s, a, sn = int(rng.integers(30)), int(rng.integers(5)), int(rng.integers(30))
        r = float(rng.choice([-1.0, 0.0, 1.0]))
        terminal = r != 0.0
        q_update_nb(a_tab, s, a, r, sn, 0.1, 0.9, terminal)
        q_trace_update_nb(b_tab, s, a, r, sn, 0.1, 0.9, 0.0, terminal, False, *tr)
        assert tr[3][0] == 0
    assert np.array_equal(a_tab, b_tab)


@pytest.mark.parametrize("consistent", [False, True])
def test_compiled_trace_update_equals_the_numpy_reference(consistent: bool) -> None:
    from twolayer.rl.qlearning import q_trace_update_nb
    from twolayer.rl.reference import q_trace_update

    rng = np.random.default_rng(4)
    got = rng.normal(size=(12, 4))
    want = got.copy()
    tr = _trace_arrays()
    trace: list[list[float]] = []
    for _ in range(3000):
        # few states, so pairs repeat and the trace both refreshes and fills up
        s, a, sn = int(rng.integers(12)), int(rng.integers(4)), int(rng.integers(12))
        r = float(rng.choice([-1.0, 1.0])) if rng.random() < 0.05 else -0.01
        terminal = r != -0.01
        d1 = q_trace_update_nb(got, s, a, r, sn, 0.2, 0.99, 0.95, terminal, consistent, *tr)
        d2 = q_trace_update(want, s, a, r, sn, 0.2, 0.99, 0.95, terminal, consistent, trace)
        assert d1 == pytest.approx(d2, abs=1e-12)
        assert tr[3][0] == len(trace)
    assert np.allclose(got, want, atol=1e-12)


def test_a_reward_reaches_back_along_the_trace_and_ends_it() -> None:
    from twolayer.rl.qlearning import q_trace_update_nb

    table = np.zeros((4, 2))
    tr = _trace_arrays()
    for s in range(3):  # three steps without reward, then +1 on the fourth
        q_trace_update_nb(table, s, 0, 0.0, s + 1, 0.5, 0.9, 0.8, False, False, *tr)
    assert tr[3][0] == 3
    q_trace_update_nb(table, 3, 1, 1.0, 0, 0.5, 0.9, 0.8, True, False, *tr)
    decay = 0.9 * 0.8
    assert table[3, 1] == pytest.approx(0.5)
    assert table[2, 0] == pytest.approx(0.5 * decay)
    assert table[1, 0] == pytest.approx(0.5 * decay**2)
    assert table[0, 0] == pytest.approx(0.5 * decay**3)
    assert tr[3][0] == 0


def test_a_step_within_its_row_bootstraps_from_the_action_taken_when_consistent() -> None:
    from twolayer.rl.qlearning import q_trace_update_nb

    # row 0: the taken action 0 is worth 0, the best one 1; row 1 is all 2
    start = np.array([[0.0, 1.0], [2.0, 2.0]])
    for consistent, s_next, after in [
        (True, 0, 0.0),  # stays in row 0: Q(0, 0)
        (False, 0, 1.0),  # stays in row 0: max Q(0, ·)
        (True, 1, 2.0),  # leaves the row: max Q(1, ·) either way
        (False, 1, 2.0),
    ]:
        table = start.copy()
        delta = q_trace_update_nb(
            table, 0, 0, -0.1, s_next, 0.5, 0.9, 0.0, False, consistent, *_trace_arrays()
        )
        assert delta == pytest.approx(-0.1 + 0.9 * after)
        assert table[0, 0] == pytest.approx(0.5 * (-0.1 + 0.9 * after))


def test_the_learner_settings_survive_a_save_load_round_trip(tmp_path) -> None:
    tables = QTables.initial(QConfig(step_cost=0.02, trace_decay=0.7, consistent=True))
    tables.save(tmp_path / "q.npz")
    back = QTables.load(tmp_path / "q.npz")
    assert back.config.step_cost == 0.02
    assert back.config.trace_decay == 0.7
    assert back.config.consistent is True
    # an archive from before the setting existed was trained with the standard operator
    data = dict(np.load(tmp_path / "q.npz"))
    del data["consistent"]
    np.savez(tmp_path / "old.npz", **data)
    assert QTables.load(tmp_path / "old.npz").config.consistent is False


def test_the_compiled_greedy_test_equals_the_numpy_reference() -> None:
    from twolayer.rl.qlearning import is_greedy_nb
    from twolayer.rl.reference import is_greedy

    rng = np.random.default_rng(3)
    seen = set()
    for _ in range(500):
        row = rng.integers(0, 3, 5).astype(float)  # ties are common
        a = int(rng.integers(5))
        got = is_greedy_nb(row, a)
        assert got == is_greedy(row, a)
        seen.add(got)
    assert seen == {True, False}
