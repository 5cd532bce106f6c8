"""bench_devices on a run that diverges: the bench keeps the diverged run's logged chunks, names
it in its table and runs the rest (here the seed-to-seed spread run)."""

import dataclasses
import json

import pytest

from bgcb_jax.config import ConfigError
from experiments.bench import bench_devices
from tests.tiny import TINY, tiny_flags


def test_a_diverged_run_is_named_and_the_bench_goes_on(tmp_path, capsys):
    """A critic learning rate of 10^30 drops every update, so chunk 2 (the first that updates
    at every iteration) diverges, on both seeds: each run keeps its two logged chunks."""
    cfg = dataclasses.replace(TINY, updates_per_iter=2, learning_starts=20)
    given = tiny_flags(cfg)  # the bench sets the budget and the checkpoints from --chunks
    flags = [x for k, v in zip(given[::2], given[1::2], strict=True)
             if k not in ("--total-env-steps", "--checkpoint-every") for x in (k, v)]
    out = bench_devices.main([*flags, "--agent.lr-critic", "1e30", "--chunks", "4",
                              "--devices", "1", "--work-dir", str(tmp_path / "w"),
                              "--out", str(tmp_path / "bench")])
    runs = out["runs"]
    assert [(r["devices"], r["seed"]) for r in runs] == [(1, 0), (1, 1)]
    for r in runs:
        assert r["diverged_chunk"] == 2 and len(r["env_steps"]) == 2
        assert r["updates_per_s"] > 0
    table = (tmp_path / "bench.txt").read_text()
    assert table.count("(diverged in chunk 2)") == 2


def test_curves_compare_as_far_as_the_shorter_and_one_chunk_has_no_throughput(tmp_path):
    """A run that diverged logs fewer chunks than its base: the gap is over the chunks both
    logged. One that diverged in chunk 1 has no throughput (None), not an error; a budget of
    one chunk is refused before anything compiles."""
    assert bench_devices.curve_gap([1.0, 2.0], [1.5, 2.0, 3.0, 4.0]) == 0.5
    d = tmp_path / "run"
    d.mkdir()
    (d / "metrics.jsonl").write_text(json.dumps({"env_steps": 20, "updates": 2,
                                                 "eval_error_mm": None}) + "\n")
    (d / "timing.jsonl").write_text(json.dumps({"chunk": 1, "env_steps": 20,
                                                "elapsed_s": 3.5}) + "\n")
    r = bench_devices.read_run(d)
    assert r["env_steps"] == [20] and r["first_chunk_s"] == 3.5
    assert r["updates_per_s"] is None and r["env_steps_per_s"] is None
    with pytest.raises(ConfigError, match=r"chunks: got 1; allowed: 2 or more"):
        bench_devices.main(["--chunks", "1"])
