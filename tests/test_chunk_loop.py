"""The one chunk loop (``runner.chunk_loop``): its hooks in the runner, over a vmapped batch of
states, and as the time-to-accuracy script drives it."""

import re
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from tiny import TINY

from bgcb_jax.training import checkpoint, policy_file, rundir, runner
from experiments.baselines import time_to_accuracy as tta


def test_loop_over_a_vmapped_batch_until_the_stop_rule():
    """Stacked states through ``jax.jit(jax.vmap(chunk))``, no end but the stop rule; the
    callbacks see the chunk index, the state, the host row and a growing elapsed time."""
    chunk = jax.jit(jax.vmap(lambda s: (s + 1.0, {"x": 2.0 * (s + 1.0)})))
    seen = []

    def on_chunk(c, state, row, elapsed):
        seen.append((c, np.asarray(state).tolist(), row["x"].tolist(), elapsed))

    state, done, row = runner.chunk_loop(
        chunk, jnp.array([0.0, 10.0, 20.0]), None, start=5, on_chunk=on_chunk,
        should_stop=lambda c, state, row, elapsed: row["x"].min() >= 6.0)
    assert done == 8 and [s[0] for s in seen] == [5, 6, 7]
    assert seen[-1][1] == [3.0, 13.0, 23.0] and seen[-1][2] == [6.0, 26.0, 46.0]
    assert isinstance(row["x"], np.ndarray) and row["x"].shape == (3,)
    assert all(a[3] <= b[3] for a, b in zip(seen, seen[1:], strict=False))
    # A bound and no stop rule: exactly n_chunks - start chunks; none when start ≥ n_chunks.
    assert runner.chunk_loop(chunk, jnp.zeros(2), 4, start=1)[1] == 4
    state, done, row = runner.chunk_loop(chunk, jnp.zeros(2), 3, start=3)
    assert done == 3 and row is None and np.asarray(state).tolist() == [0.0, 0.0]


def test_runner_hooks_see_the_logged_rows_and_stop_with_a_checkpoint(tmp_path):
    """``execute``'s on_chunk gets the rows metrics.jsonl gets; a True from should_stop ends the
    run after that chunk with a checkpoint there, and the run resumes to the end."""
    d = tmp_path / "run"
    rows = []
    last = runner.run(TINY, d, progress=False, tensorboard=False,
                      on_chunk=lambda c, state, row, elapsed: rows.append((c, row, elapsed)),
                      should_stop=lambda c, state, row, elapsed: row["chunk"] == 2)
    assert [c for c, _, _ in rows] == [0, 1] and last == rows[-1][1]
    assert [r for _, r, _ in rows] == rundir.read_jsonl(d / rundir.METRICS)
    timing = rundir.read_jsonl(d / rundir.TIMING)
    assert [t["elapsed_s"] for t in timing] == [round(e, 3) for _, _, e in rows]
    assert checkpoint.latest_step(d) == 2
    runner.run(None, d, resume=True, progress=False, tensorboard=False)
    assert [r["chunk"] for r in rundir.read_jsonl(d / rundir.METRICS)] == [1, 2, 3, 4]


def test_the_terminal_tells_the_compile_and_ends_with_the_stop(tmp_path, capsys, monkeypatch):
    """Two lines frame the compile, with its seconds and what the compile cache did (a
    resume in the same process reads the program the first start wrote). The bar's clock
    starts after the compile and again after a chunk with warm-up iterations (TINY's first),
    so its first rate and ETA are of the second chunk alone, while timing.jsonl's clock counts
    the compile. A stop's message is the last line, under the closed bar."""
    updates = []  # the bar's elapsed seconds at each update

    class Bar(runner.tqdm):  # on stdout, so the bar and the lines are in one stream
        def __init__(self, *a, **kw):
            super().__init__(*a, **{**kw, "file": sys.stdout})

        def update(self, n=1):
            super().update(n)
            updates.append(self.format_dict["elapsed"])

    monkeypatch.setattr(runner, "tqdm", Bar)
    compiled = re.compile(r"compiled the training program in ([\d.]+) s \(tracing [\d.]+ s, "
                          r"XLA [\d.]+ s\); compile cache (hit|miss) \((\d+) read")
    d, chunks = tmp_path / "run", []

    def start(resume: bool, **kw) -> tuple[list[str], re.Match]:
        """The run's lines on the terminal, and the match of the one after the compile."""
        runner.run(None if resume else TINY, d, resume=resume, tensorboard=False,
                   on_chunk=lambda c, state, row, elapsed: chunks.append((row, elapsed)), **kw)
        out = [x for x in capsys.readouterr().out.splitlines() if x.strip()]
        i = [i for i, x in enumerate(out) if x.startswith("compiling the training program")]
        assert len(i) == 1 and out[i[0] - 1].startswith("bgcb_jax: preset"), out
        m = compiled.match(out[i[0] + 1])
        assert m, out
        return out, m

    _, m = start(False, max_chunks=2)
    (first, t1), (second, t2) = chunks
    assert t1 > float(m[1])  # timing.jsonl's clock counts the compile
    assert first["learning_fraction"] < 1 and second["learning_fraction"] == 1
    assert len(updates) == 1 and 0 < updates[0] <= t2 - t1 + 0.05, (updates, t1, t2)
    out, m = start(True, max_seconds=1e-6)
    assert out[-1] == "time budget of 0 s reached; checkpoint at chunk 3 is complete"
    assert "step/s" in out[-2], out[-3:]  # the closed bar, just above
    assert m[2] == "hit" and int(m[3]) >= 1, m[0]


def test_time_to_accuracy_stop_rule():
    """The budget or the last threshold stops the clock; the earlier thresholds do not."""
    clock = tta.Clock(budget_s=100.0)
    assert not clock.stop(0, None, None, 50.0) and clock.stop(0, None, None, 100.0)
    clock.record(10, 4.0, elapsed=1.0)
    assert clock.reached == {"10mm": 1.0, "5mm": 1.0, "3mm": None}
    assert not clock.stop(0, None, None, 2.0)
    clock.record(20, 2.5, elapsed=2.0)
    assert clock.stop(0, None, None, 2.0) and clock.result("x", 2, "hw")["best_mm"] == 2.5


# ≈ 40 s: time_to_accuracy end to end; its stop rule is tested above without training
@pytest.mark.slow
def test_time_to_accuracy_runs_at_least_one_chunk_and_saves_it(tmp_path):
    """A spent budget still runs one chunk: one point on the curve, its state saved as a run
    directory at step 1."""
    res = tta.run(TINY, budget_s=0.0, pairs=2, run_dir=str(tmp_path / "tta"))
    (point,) = res["curve"]
    assert point["env_steps"] == TINY.iters_per_chunk * TINY.num_envs
    assert 0 < point["error_mm"] < 1000 and res["best_mm"] == point["error_mm"]
    assert checkpoint.latest_step(tmp_path / "tta") == 1
    _, meta = policy_file.restore_policy(tmp_path / "tta")
    assert meta["step"] == 1 and meta["env_steps"] == point["env_steps"]
