"""The launch counter of experiments/bench/hlo_kernels.py on programs whose structure is known."""

import jax
import jax.numpy as jnp
import pytest

from experiments.bench.hlo_kernels import kernel_counts, loop_launches


def _compiled_text(f, *args) -> str:
    return jax.jit(f).lower(*args).compile().as_text()


def _scan(n_ops: int, trips: int):
    def f(x):
        def body(c, _):
            for i in range(n_ops):
                # a matrix product per op: XLA cannot fuse two of them into one kernel
                c = jnp.tanh(c @ c.T + i)
            return c, None
        return jax.lax.scan(body, x, None, trips)[0]
    return f


def test_loop_found_by_trip_count_and_grows_with_its_body():
    x = jnp.ones((8, 8))
    one = kernel_counts(_compiled_text(_scan(1, 7), x))
    three = kernel_counts(_compiled_text(_scan(3, 7), x))
    assert loop_launches(one, 7) is not None and loop_launches(three, 7) is not None
    assert loop_launches(three, 7) > loop_launches(one, 7)
    assert loop_launches(one, 5) is None
    assert three["total"] >= loop_launches(three, 7)


def test_nested_loops_count_the_inner_body_inside_the_outer():
    def f(x):
        def outer(c, _):
            return _scan(2, 3)(c), None
        return jax.lax.scan(outer, x, None, 4)[0]

    k = kernel_counts(_compiled_text(f, jnp.ones((8, 8))))
    assert loop_launches(k, 4) >= loop_launches(k, 3) > 0


def test_no_entry_is_an_error():
    with pytest.raises(ValueError, match="ENTRY"):
        kernel_counts("HloModule empty\n")


def test_bench_update_slope_separates_update_from_environment_step():
    from experiments.bench.bench_update import slopes

    # 0.2 ms of environment step and loop per iteration, 0.5 ms per update
    rows = [{"case": "base", "n_g": 2, "ms_per_iter": 0.2 + 2 * 0.5},
            {"case": "base8", "n_g": 8, "ms_per_iter": 0.2 + 8 * 0.5},
            {"case": "cmdbuf", "xla_flags": "x", "error": "failed"}]
    s = slopes(rows)
    assert set(s) == {"base8"}
    assert s["base8"]["ms_per_update"] == pytest.approx(0.5)
    assert s["base8"]["updates_per_s_from_slope"] == pytest.approx(2000)
    assert s["base8"]["env_and_loop_ms_per_iter"] == pytest.approx(0.2)


def test_bench_update_refuses_unknown_cases_before_running_any():
    from bgcb_jax.config import ConfigError
    from experiments.bench.bench_update import main

    with pytest.raises(ConfigError, match="cases: got \\['fast'\\]"):
        main(["--cases", "fast"])


@pytest.mark.parametrize("n_step", [1, 3])
def test_bench_prefill_fills_every_column_the_buffer_has(n_step):
    import dataclasses

    import numpy as np
    from tiny import TINY

    from bgcb_jax.env import make_env
    from bgcb_jax.training.learner import init_state
    from experiments.bench.bench_train import prefill

    cfg = dataclasses.replace(TINY, agent=dataclasses.replace(TINY.agent, n_step=n_step))
    env = make_env(cfg.env)
    state = prefill(init_state(cfg, env, jax.random.PRNGKey(0)), 32, env.obs_dim,
                    env.action_dim)
    buf = state.buffer
    assert int(buf.size) == 32 and int(state.inserted) == 32
    if n_step == 1:
        assert buf.discount is None
    else:
        np.testing.assert_allclose(np.asarray(buf.discount[:32]), 0.99**3, rtol=1e-6)
