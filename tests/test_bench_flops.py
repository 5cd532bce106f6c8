"""experiments/bench/bench_flops.py on a tiny learner: XLA's FLOPs of one update, how they
scale with the batch and the width, and the fraction of a matrix-product peak."""

import dataclasses
import types

import pytest

from bgcb_jax.config import AgentConfig, TrainConfig

# DAER and the cerebellum on (the defaults), 4·batch rows prefilled within the buffer.
BASE = TrainConfig(num_envs=2, updates_per_iter=1, learning_starts=0, total_env_steps=80,
                   iters_per_chunk=10, eval_pairs=0,
                   agent=AgentConfig(hidden=32, batch_size=64, buffer_size=1024,
                                     recent_size=512))


def _with(**agent) -> TrainConfig:
    return dataclasses.replace(BASE, agent=dataclasses.replace(BASE.agent, **agent))


@pytest.fixture(scope="module")
def measured():
    """The base case's row (one update timed, against a small product's peak) and the FLOPs
    of one update with twice the batch and with twice the width (compiled for the shapes of
    their states alone), and with each part of the update turned off."""
    from experiments.bench.bench_flops import PARTS, bench_case, matmul_peak, update_cost, without

    peak = matmul_peak(256, 2, 2)
    row = bench_case(BASE, updates=1, reps=1, peak_flops_per_s=peak["flops_per_s"])
    flops = {"base": row["flops_per_update"],
             "batch2": update_cost(_with(batch_size=128))["flops"],
             "hidden2": update_cost(_with(hidden=64))["flops"],
             **{f"-{p}": update_cost(without(BASE, p))["flops"] for p in PARTS}}
    return peak, row, flops


def test_cost_reads_a_dict_and_a_list_of_dicts():
    from experiments.bench.bench_flops import cost

    want = {"flops": 6.0, "bytes_accessed": 8.0, "transcendentals": None}
    for ca in ({"flops": 6, "bytes accessed": 8}, [{"flops": 6, "bytes accessed": 8}]):
        assert cost(types.SimpleNamespace(cost_analysis=lambda ca=ca: ca)) == want
    with pytest.raises(RuntimeError, match="no FLOPs"):
        cost(types.SimpleNamespace(cost_analysis=lambda: [{}]))


def test_the_lowered_count_is_taken_on_the_host_cpu(monkeypatch):
    """lowered_cost counts from shapes alone, lowered with the host's CPU device as the
    default (so a GPU process counts on the CPU too): 2·m·n·k FLOPs for an (m, k)·(k, n)
    product, whether the arguments are arrays or shapes, the learner's update as jit's own
    lowering counts it, and a clear error where the CPU backend is not loaded."""
    import jax
    import jax.numpy as jnp

    from experiments.bench import bench_flops
    from experiments.bench.bench_flops import cost, count_updates, learner_state, lower_updates

    seen = []
    monkeypatch.setattr(bench_flops, "cost",
                        lambda stage: seen.append(jax.config.jax_default_device) or cost(stage))
    a, b = jnp.ones((8, 16)), jnp.ones((16, 4))
    shapes = [jax.ShapeDtypeStruct(x.shape, x.dtype) for x in (a, b)]
    counts = [bench_flops.lowered_cost(jnp.dot, *xs)["flops"] for xs in ((a, b), shapes)]
    assert counts == [2 * 8 * 16 * 4] * 2
    assert seen == [jax.devices("cpu")[0]] * 2
    state = learner_state(BASE, abstract=True)
    assert count_updates(BASE, state, 1) == cost(lower_updates(BASE, state, 1))

    def no_cpu(*backend):
        raise RuntimeError("Unknown backend cpu")

    monkeypatch.setattr(jax, "devices", no_cpu)
    with pytest.raises(RuntimeError, match="JAX_PLATFORMS"):
        bench_flops.lowered_cost(jnp.dot, a, b)


def test_flops_grow_with_batch_and_width(measured):
    _, _, flops = measured
    assert flops["base"] > 0
    # Every per-sample product is linear in the batch; only the optimiser steps on the
    # parameters are not (and DAER's top-k is n log n), so doubling the batch gives close
    # to twice the FLOPs.
    assert 1.6 < flops["batch2"] / flops["base"] <= 2.05  # 2.05: the top-k's n log n
    # Units × units layers are quadratic in the width, the input and output layers linear.
    assert 2.0 < flops["hidden2"] / flops["base"] < 4.0


def test_each_part_of_the_update_costs_flops(measured):
    from experiments.bench.bench_flops import add_shares

    _, row, flops = measured
    # DAER scores the newest 2·batch rows; the cerebellum adds its step and a second-order
    # gradient: turning either off leaves fewer FLOPs, but not none.
    for part in ("-DAER", "-CB"):
        assert 0 < flops[part] < flops["base"]
    rows = add_shares({"base": row, "base -CB": {**row, "flops_per_update": flops["-CB"],
                                                 "s_per_update": row["s_per_update"] / 2}})
    assert rows["base -CB"]["flops_share"] == 1 - flops["-CB"] / flops["base"]
    assert rows["base -CB"]["time_share"] == 0.5
    assert "flops_share" not in rows["base"]


def test_fraction_of_a_measured_peak(measured):
    peak, row, _ = measured
    # The lowered product counts 2·n³ FLOPs and its 1/√n scaling n² more, on every backend.
    assert peak["flops_per_product"] == 2 * 256**3 + 256**2
    assert row["flops_per_update"] > 0 and row["bytes_per_update"] > 0
    # The compiled program is XLA's optimised one: close to the lowered count on a CPU.
    assert 0.8 < row["compiled_flops_per_update"] / row["flops_per_update"] < 1.2
    # one update: the counted (unrolled) program and the timed one (a scan of one) count alike
    assert row["timed_program_flops"] == row["flops_per_update"]
    assert row["skipped_updates"] == 0
    assert 0 < row["fraction_of_peak"] <= 1.5


def test_tidy_rows_have_the_tables_columns_and_replace_their_own(tmp_path):
    from experiments.bench.bench_flops import TIDY, tidy_rows
    from experiments.tools.results_data import read_csv, replace_named, write_csv

    hw = {"jax_device": "cpu", "jax_platform": "cpu", "cpu": "X", "cores": 2, "jax": "0",
          "date": "2000-01-01", "loadavg_start": 1.0}
    peak = {"size": 8, "products": 1, "flops_per_product": 1024.0, "flops_per_s": 1e9,
            "flops_per_s_best": 1e9}
    res = {"hardware": hw, "loadavg_end": 2.0, "command": "c", "matmul_precision": "default",
           "matmul": {"before": peak, "after": peak}, "rows": {"small": dict.fromkeys(TIDY, 1)}}
    path = tmp_path / "throughput.csv"
    header = ["study", "name", "case", "quantity", "value", "device", "cpu", "date", "command",
              "note"]
    write_csv(path, [{**dict.fromkeys(header, "x"), "study": "other"}], header)
    for _ in range(2):  # the second write replaces the first's rows
        replace_named(path, tidy_rows(res, "n", note="busy"))
    rows = read_csv(path)
    assert list(rows[0]) == header
    assert [r["study"] for r in rows].count("other") == 1
    ours = [r for r in rows if r["study"] == "bench_flops"]
    assert len(ours) == len(TIDY) + 2 * 4
    assert all(r["cpu"] == "X, 2 cores" and r["note"].endswith("(busy)") for r in ours)


def test_the_extra_cases_change_only_what_they_name():
    from bgcb_jax.config import preset, validate
    from experiments.bench.bench_flops import CASES, case_config

    wide, big = case_config("wide"), validate(case_config("wide-2x8192"))
    assert wide == preset("wide") and case_config("small") == preset("cpu")
    assert (big.updates_per_iter, big.agent.batch_size) == (2, 8192)
    assert big.updates_per_iter * big.agent.batch_size == \
        wide.updates_per_iter * wide.agent.batch_size
    # nothing else differs from the wide preset
    assert dataclasses.replace(big, updates_per_iter=8, agent=dataclasses.replace(
        big.agent, batch_size=2048)) == wide
    # the -score1 cases: their learner with B_o scored once an iteration, nothing else changed
    for case in ("small", "wide"):
        c = validate(case_config(f"{case}-score1"))
        assert c.agent.daer_scoring == "iteration"
        assert dataclasses.replace(c, agent=dataclasses.replace(
            c.agent, daer_scoring="update")) == case_config(case)
    assert set(CASES) == {"small", "wide", "wide-2x8192", "small-score1", "wide-score1"}


def test_scoring_once_an_iteration_counts_fewer_flops_and_the_updates_fill_iterations():
    """Per update, the count of an iteration of n_g = 2 updates whose B_o is scored once leaves
    out one scoring of the two: fewer FLOPs than scoring before each update, by less than all
    of DAER's. A timed program's updates must fill whole iterations."""
    from bgcb_jax.config import ConfigError
    from experiments.bench.bench_flops import update_cost, updates_fn, without

    two = dataclasses.replace(BASE, updates_per_iter=2)
    once = dataclasses.replace(two, agent=dataclasses.replace(two.agent,
                                                              daer_scoring="iteration"))
    each, one, off = (update_cost(c)["flops"] for c in (two, once, without(two, "DAER")))
    assert off < one < each
    # One of the two scorings saved: about half of DAER's FLOPs, less the draws both keep.
    assert 0.3 < (each - one) / (each - off) < 0.52
    assert update_cost(BASE)["flops"] == pytest.approx(
        update_cost(dataclasses.replace(BASE, agent=dataclasses.replace(
            BASE.agent, daer_scoring="iteration")))["flops"], rel=1e-4)  # its key splits
    with pytest.raises(ConfigError, match="updates: got 3; allowed: a multiple of"):
        updates_fn(two, 3)
