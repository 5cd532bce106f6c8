"""The one chunk loop (``runner.chunk_loop``): its hooks in the runner, over a vmapped batch of
states, and as the time-to-accuracy script drives it."""

import re
import subprocess
import sys
import time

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
    # process_s counts from the process's start: the same offset on every line, the test
    # process's age when the loop started.
    offsets = [t["process_s"] - t["elapsed_s"] for t in timing]
    assert offsets[0] > 0 and max(offsets) - min(offsets) < 0.002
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
    assert "99pct" not in clock.reached and clock.result("x", 2, "hw")["success_pairs"] is None


def _errors(within: int, n: int = 1000, at: float = 0.001) -> np.ndarray:
    """Final errors (m) of n pairs: ``within`` of them at ``at``, the rest at 10 mm."""
    return np.where(np.arange(n) < within, at, 0.010).astype(np.float32)


def test_time_to_accuracy_times_99pct_at_the_first_evaluation_that_reaches_it():
    """With success pairs the clock records the first evaluation with ≥ 99 % of them within
    the threshold (an error equal to it counting, as in the eval command's share), a later one
    does not move it, and the stop rule waits for it after the last mean-error threshold."""
    clock = tta.Clock(budget_s=100.0, success_pairs=1000, threshold=0.003)
    clock.record(10, 2.5, elapsed=1.0, success_errors=_errors(989))
    assert clock.reached == {"10mm": 1.0, "5mm": 1.0, "3mm": 1.0, "99pct": None}
    assert not clock.stop(0, None, None, 1.0)  # 3 mm beaten, 98.9 % within: not yet
    clock.record(20, 3.5, elapsed=2.0, success_errors=_errors(990, at=0.003))
    assert clock.reached["99pct"] == 2.0 and clock.stop(0, None, None, 2.0)
    clock.record(30, 2.0, elapsed=3.0, success_errors=_errors(1000))
    assert clock.reached == {"10mm": 1.0, "5mm": 1.0, "3mm": 1.0, "99pct": 2.0}
    assert [p["success_rate"] for p in clock.curve] == [0.989, 0.99, 1.0]
    res = clock.result("x", 100, "hw")
    assert (res["success_pairs"], res["success_threshold_mm"]) == (1000, 3.0)
    # The budget still ends a run that never gets there; a share just above the threshold
    # (3.01 mm) is outside it.
    late = tta.Clock(budget_s=10.0, success_pairs=100, threshold=0.003)
    late.record(10, 1.0, elapsed=5.0, success_errors=_errors(98, 100) + np.float32(0.00001))
    assert late.reached["99pct"] is None and late.curve[0]["success_rate"] == 0.98
    late.record(10, 1.0, elapsed=6.0, success_errors=_errors(100, 100, at=0.00301))
    assert late.reached["99pct"] is None and late.curve[1]["success_rate"] == 0.0
    assert not late.stop(0, None, None, 6.0) and late.stop(0, None, None, 10.0)
    with pytest.raises(ValueError, match="got 99 success errors"):
        late.record(10, 1.0, elapsed=7.0, success_errors=_errors(99, 99))


def test_time_to_accuracy_takes_a_count_within_from_an_evaluator_that_reports_only_it():
    """An evaluator that reports the count within the threshold (Brax's, through the
    baselines) times 99 % as the errors do; a count outside 0..pairs is refused."""
    clock = tta.Clock(budget_s=100.0, success_pairs=1000, threshold=0.003)
    clock.record(10, 2.5, elapsed=1.0, success_within=989)
    clock.record(20, 2.5, elapsed=2.0, success_within=990)
    assert clock.reached["99pct"] == 2.0
    assert [p["success_rate"] for p in clock.curve] == [0.989, 0.99]
    for bad in (-1, 1001):
        with pytest.raises(ValueError, match=f"{bad} pairs within the threshold of the 1000"):
            clock.record(30, 2.5, elapsed=3.0, success_within=bad)
    with pytest.raises(ValueError, match="not both"):
        clock.record(30, 2.5, elapsed=3.0, success_errors=_errors(1000), success_within=1000)
    assert len(clock.curve) == 2
    fresh = tta.Clock(budget_s=100.0, success_pairs=1000, threshold=0.003)
    with pytest.raises(ValueError, match="1001 pairs"):
        fresh.record(10, 1.0, elapsed=1.0, success_within=1001)
    assert fresh.reached["3mm"] is None and not fresh.curve  # a refused one changes nothing


@pytest.mark.parametrize("argv, field", [(["--success-pairs", "-1"], "success_pairs: got -1"),
                                         (["--pairs", "0"], "pairs: got 0"),
                                         (["--score-run", "nowhere", "--pairs", "0"],
                                          "pairs: got 0")])
def test_time_to_accuracy_refuses_pair_counts_before_compiling(argv, field, monkeypatch):
    """A pair count no evaluation can score: ConfigError naming the option, the value and what
    is allowed, before the start-up checks (none of which run) or any compile."""
    from bgcb_jax.config import ConfigError
    from bgcb_jax.training import startup

    monkeypatch.setattr(startup, "start", lambda *a, **k: pytest.fail("started"))
    with pytest.raises(ConfigError, match=f"{field}; allowed: an integer ≥"):
        tta.main(["cpu", *argv])


# ≈ 2 CPU-minutes: time_to_accuracy end to end, then the eval command on its saved policy;
# its stop rule is tested above without training
@pytest.mark.slow
def test_time_to_accuracy_runs_at_least_one_chunk_and_saves_it(tmp_path):
    """A spent budget still runs one chunk: one point on the curve, its state saved as a run
    directory at step 1. The point's share within the threshold is the eval command's on as
    many pairs for the saved policy (a threshold of 0.45 m, the untrained policy's errors'
    range, so that the share is neither 0 nor 1), and the time to 99 % is recorded."""
    from dataclasses import replace

    from bgcb_jax.eval import evaluate_checkpoint

    cfg = replace(TINY, env=replace(TINY.env, threshold=0.45))
    res = tta.run(cfg, budget_s=0.0, pairs=2, run_dir=str(tmp_path / "tta"), success_pairs=16)
    (point,) = res["curve"]
    assert point["env_steps"] == TINY.iters_per_chunk * TINY.num_envs
    assert res["startup_s"] > 0  # the test process's imports and start-up, before the clock
    assert 0 < point["error_mm"] < 1000 and res["best_mm"] == point["error_mm"]
    assert 0 < point["eval_s"] < res["curve"][0]["elapsed_s"]
    assert checkpoint.latest_step(tmp_path / "tta") == 1
    _, meta = policy_file.restore_policy(tmp_path / "tta")
    assert meta["step"] == 1 and meta["env_steps"] == point["env_steps"]
    want = evaluate_checkpoint(tmp_path / "tta", pairs=(16,))[0]["pairs_16"]
    assert 0 < point["success_rate"] < 1
    assert point["success_rate"] == pytest.approx(want["success_rate"])
    assert (res["success_pairs"], res["success_threshold_mm"]) == (16, pytest.approx(450.0))
    assert "99pct" in res["reached_s"] and res["reached_s"]["99pct"] is None


def test_process_age_counts_from_the_process_start():
    """``rundir.process_age_s``: the seconds since the process started, imports included, not
    since the module was imported."""
    code = ("import time; time.sleep(0.5); from bgcb_jax.training.rundir import process_age_s; "
            "print(process_age_s())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=120).stdout
    assert 0.5 <= float(out) < 60
    a = rundir.process_age_s()
    time.sleep(0.05)
    assert 0.04 < rundir.process_age_s() - a < 1


def test_the_evaluation_compiles_on_a_thread_beside_the_first_chunk(capsys):
    """The logged evaluation is traced and compiled once, on a thread started before the loop
    dispatches the first chunk (not in the caller's thread), for the policy's shapes; its line
    on the terminal comes at the first call, and later calls run the compiled program."""
    import threading

    traces = []
    evaluate = jax.jit(lambda p: traces.append(threading.current_thread().name)
                       or {"eval_error_mm": 2.0 * p})
    run = runner._compiled_beside_the_first_chunk(evaluate, jnp.float32(0.0), primary=True)
    assert capsys.readouterr().out == ""
    assert float(run(jnp.float32(3.0))["eval_error_mm"]) == 6.0
    assert float(run(jnp.float32(4.0))["eval_error_mm"]) == 8.0
    out = capsys.readouterr().out.splitlines()
    assert traces == ["compile the evaluation"] and len(out) == 1
    assert re.match(r"compiled the evaluation in [\d.]+ s \(tracing [\d.]+ s, XLA [\d.]+ s\) "
                    r"beside the first chunk; compile cache ", out[0]), out
    silent = runner._compiled_beside_the_first_chunk(jax.jit(lambda p: {"e": p}),
                                                     jnp.float32(0.0), primary=False)
    silent(jnp.float32(1.0))
    assert capsys.readouterr().out == ""


def test_a_process_that_exits_while_the_evaluation_compiles_keeps_its_exit_code():
    """A run that ends before the evaluation's first call (an error in the first chunk, say)
    exits with its own code: the process waits for the compile's thread rather than tearing
    it down inside XLA (a daemon thread there aborted the process with 134)."""
    code = ("import jax, jax.numpy as jnp\n"
            "from bgcb_jax.training import runner\n"
            "def slow(p):\n"
            "    for i in range(400):\n"
            "        p = jnp.sin(p) * 1.0001 + jnp.cos(p * i)\n"
            "    return {'eval_error_mm': p.sum()}\n"
            "run = runner._compiled_beside_the_first_chunk(jax.jit(slow), jnp.zeros(64), True)\n"
            "import time; time.sleep(0.5)\n"  # the tracing done, XLA compiling
            "raise SystemExit(4)\n")
    for _ in range(2):
        done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                              timeout=300)
        assert done.returncode == 4, done.stderr[-2000:]
        assert "compiled the evaluation" not in done.stdout  # it was never called


def test_a_failed_evaluation_compile_is_raised_at_its_first_call():
    """What the thread's compile raised (an out-of-memory error, a bad shape) reaches the
    loop's thread at the evaluation's first call, as the same exception."""
    def bad(p):
        raise ValueError("no evaluation for this policy")

    run = runner._compiled_beside_the_first_chunk(jax.jit(bad), jnp.float32(0.0), primary=True)
    with pytest.raises(ValueError, match="no evaluation for this policy"):
        run(jnp.float32(1.0))
