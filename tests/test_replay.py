"""Ring buffer and DAER (eqs 28–31): bounds, counts, B_o = top-|δ| of the newest 2m."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bgcb_jax.agent import replay

OBS, ACT = 3, 2


def _tr(rewards):
    r = jnp.asarray(rewards, jnp.float32)
    n = r.shape[0]
    return replay.Transition(
        obs=jnp.tile(r[:, None], (1, OBS)),
        action=jnp.tile(r[:, None], (1, ACT)),
        reward=r,
        next_obs=jnp.tile(r[:, None], (1, OBS)) + 0.5,
        terminal=jnp.zeros((n,), bool),
    )


_insert = jax.jit(replay.insert)
_daer = jax.jit(replay.daer_indices, static_argnums=(2, 4, 5, 6))


def _filled(cap, n, chunk=8):
    """A buffer of capacity ``cap`` after inserting rewards 0, 1, …, n−1 in chunks.

    The last chunk is padded with invalid rows, so one compiled insert serves every chunk.
    """
    buf = replay.init(cap, OBS, ACT)
    for s in range(0, n, chunk):
        r = np.arange(s, s + chunk, dtype=np.float32)
        buf = _insert(buf, _tr(r), r < n)
    return buf


def test_init_shapes():
    buf = replay.init(10, OBS, ACT)
    assert buf.obs.shape == (10, OBS) and buf.action.shape == (10, ACT)
    assert buf.reward.shape == buf.terminal.shape == (10,)
    assert int(buf.ptr) == int(buf.size) == 0 and buf.capacity == 10


def test_insert_order_and_wrap():
    buf = _filled(10, 4)
    assert int(buf.size) == 4 and int(buf.ptr) == 4
    np.testing.assert_array_equal(buf.reward[:4], [0, 1, 2, 3])
    buf = _filled(10, 23)
    assert int(buf.size) == 10 and int(buf.ptr) == 3
    # newest first: 22, 21, ..., 13
    newest = buf.reward[replay.newest_rows(buf, jnp.arange(10))]
    np.testing.assert_array_equal(newest, np.arange(22, 12, -1))


def test_invalid_rows_never_written():
    buf = _filled(10, 3)
    valid = np.array([True, False, True, False, False, True])
    r = np.array([100.0, np.nan, 101.0, np.nan, np.nan, 102.0])
    buf = replay.insert(buf, _tr(r), valid)
    assert int(buf.size) == 6 and int(buf.ptr) == 6
    np.testing.assert_array_equal(buf.reward[:6], [0, 1, 2, 100, 101, 102])
    assert np.all(np.isfinite(buf.obs)) and np.all(np.isfinite(buf.reward))
    np.testing.assert_array_equal(buf.reward[6:], 0)
    # Across the wrap as well.
    buf = replay.insert(buf, _tr([np.nan, 7.0, 8.0, np.nan, 9.0, 10.0]),
                        np.array([False, True, True, False, True, True]))
    assert int(buf.ptr) == 0 and int(buf.size) == 10
    np.testing.assert_array_equal(buf.reward, [0, 1, 2, 100, 101, 102, 7, 8, 9, 10])
    buf = replay.insert(buf, _tr([np.nan, 11.0]), np.array([False, True]))
    assert int(buf.ptr) == 1 and float(buf.reward[0]) == 11.0
    assert np.all(np.isfinite(buf.reward))


def test_insert_too_many_rejected():
    with pytest.raises(ValueError):
        replay.insert(replay.init(3, OBS, ACT), _tr(np.arange(4)), np.ones(4, bool))


def test_sample_uniform_within_filled_part():
    buf = _filled(64, 17)
    b = replay.sample_uniform(buf, jax.random.PRNGKey(0), 500)
    assert b.obs.shape == (500, OBS) and b.reward.shape == (500,)
    assert set(np.asarray(b.reward).astype(int)) == set(range(17))


@pytest.mark.parametrize(
    "cap,n,rho,recent_cap,want",
    [
        (1000, 50, 0.01, 100, 10),    # part-full, ⌊n_D ρ⌋ binds
        (1000, 5, 0.01, 100, 5),      # part-full, |D| binds
        (1000, 500, 0.5, 100, 100),   # n_r binds
        (64, 64, 1.0, 1000, 64),      # full
        (64, 257, 0.5, 1000, 32),     # wrapped
        (64, 257, 1.0, 10, 10),       # wrapped, n_r binds
        (1000, 0, 0.5, 100, 1),       # empty: at least one
        (1000, 3, 0.0001, 100, 1),    # ⌊n_D ρ⌋ = 0: at least one
    ],
)
def test_recent_bounds(cap, n, rho, recent_cap, want):
    buf = _filled(cap, n) if n else replay.init(cap, OBS, ACT)
    assert int(replay.recent_count(buf, rho, recent_cap)) == want


@pytest.mark.parametrize("rho", [0.0, 0.01, 0.3, 0.5, 0.77, 1.0])
@pytest.mark.parametrize("m", [1, 16, 256])
def test_daer_counts_sum_to_m(rho, m):
    n_r, n_o = replay.daer_counts(m, rho, 3.0)
    assert int(n_r) + int(n_o) == m
    assert int(n_o) == int(np.ceil(m * np.float32(rho) / 3.0))
    assert int(n_r) == int(np.floor(m * (1 - np.float32(rho) / 3.0) + 1e-6))


def _td_fn(batch):
    # A known |δ| without ties, peaking at reward 45.3: the top set is not the newest rows.
    return -jnp.abs(batch.reward - 45.3)


@pytest.mark.parametrize("cap,n", [(1000, 60), (64, 64), (64, 200), (1000, 5)])
def test_daer_sets(cap, n):
    m, rho, gamma_ratio, recent_cap = 16, 0.6, 3.0, 1000
    buf = _filled(cap, n)
    rewards_newest = np.arange(n - 1, -1, -1)[: min(cap, n)]  # newest first
    # B_o: exactly the top-m |δ| among the newest min(2m, |D|).
    cand = rewards_newest[: min(2 * m, n)]
    bo_rows, n_bo = replay.optimal_rows(buf, m, _td_fn)
    top = set(cand[np.argsort(np.abs(cand - 45.3))][: min(m, len(cand))])
    got = set(np.asarray(buf.reward[bo_rows[: int(n_bo)]]).astype(int))
    assert int(n_bo) == min(m, len(cand)) and got == top

    n_br = int(replay.recent_count(buf, rho, recent_cap))
    recent = set(rewards_newest[:n_br])
    _, n_o = replay.daer_counts(m, rho, gamma_ratio)
    seen_opt, seen_rec = set(), set()
    for seed in range(20):
        idx, from_opt = _daer(buf, jax.random.PRNGKey(seed), m, rho, recent_cap, gamma_ratio,
                               _td_fn)
        assert idx.shape == (m,) and int(from_opt.sum()) == int(n_o)
        r = np.asarray(buf.reward[idx]).astype(int)
        seen_opt |= set(r[np.asarray(from_opt)])
        seen_rec |= set(r[~np.asarray(from_opt)])
    assert seen_opt <= top and seen_rec <= recent
    assert len(seen_opt) > 1 and len(seen_rec) > 1
    # B_o given (draw_daer): the optimal draws come from the given set alone, the recent ones
    # are those daer_indices draws with the same key
    inside, from_opt = _daer(buf, jax.random.PRNGKey(3), m, rho, recent_cap, gamma_ratio,
                             _td_fn)
    one_row = (jnp.full((m,), bo_rows[-1]), jnp.int32(1))
    given, given_opt = replay.draw_daer(buf, jax.random.PRNGKey(3), m, rho, recent_cap,
                                        gamma_ratio, one_row)
    given, inside, from_opt = map(np.asarray, (given, inside, from_opt))
    assert np.array_equal(np.asarray(given_opt), from_opt)
    assert (given[from_opt] == int(bo_rows[-1])).all()
    assert np.array_equal(given[~from_opt], inside[~from_opt])
    batch = replay.gather(buf, given)
    assert batch.obs.shape == (m, OBS) and batch.reward.shape == (m,)


def test_daer_recent_only_when_rho_zero():
    buf = _filled(1000, 300)
    idx, from_opt = _daer(buf, jax.random.PRNGKey(0), 16, 0.0, 1000, 3.0, _td_fn)
    assert not bool(from_opt.any())
    assert set(np.asarray(buf.reward[idx]).astype(int)) <= {299}  # |B_r| = max(⌊0⌋, 1) = 1
