"""bench_devices on a run that diverges: the bench keeps the diverged run's logged chunks, names
it in its table and runs the rest (here the seed-to-seed spread run)."""

import dataclasses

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
