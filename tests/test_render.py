"""Video of evaluation episodes: MuJoCo's renderer on the CPU (OSMesa) draws the published G3
policy's recorded episodes, and ``python -m bgcb_jax.eval --video`` writes a file that reads
back. The in-process rollout and the CLI's compile the same program, so the CLI subprocess
reads it from the persistent compilation cache (conftest.py)."""

import os
import sys
from pathlib import Path

import bounds
import numpy as np
import pytest
from tiny import gl_ok

from bgcb_jax.config import RenderConfig
from bgcb_jax.env import render
from bgcb_jax.eval import evaluate_checkpoint, main

RUN = (Path(__file__).resolve().parents[1] / "experiments" / "results" / "policies"
       / "gpu_tta_seed1_2026-12-15.msgpack")
RCFG = RenderConfig(frame_ms=50, hold_frames=2)



pytestmark = pytest.mark.skipif(
    not gl_ok() and not os.environ.get("CI"),
    reason="no GL backend for MuJoCo (apt-get install libosmesa6); CI installs it, and fails")


@pytest.fixture(scope="module")
def episodes():
    """Two recorded episodes of the published policy (the CLI's --pairs 2 rollout)."""
    results, paths = evaluate_checkpoint(RUN, pairs=(2,), record_states=True)
    return results, paths["states"]


def test_rollout_records_the_scored_states(episodes):
    results, st = episodes
    steps = st["env"].cfg.episode_steps
    assert st["qpos"].shape == (2, steps, 2) and st["act"].shape == (2, steps, 9)
    assert st["noise_on"].shape == (2, steps) and not st["noise_on"].any()  # no noise asked
    assert np.all((st["act"] >= 0) & (st["act"] <= 1)) and st["act"].max() > 0.1
    assert results["pairs_2"]["pairs"] == 2


def test_frames_show_the_arm_the_target_and_its_motion(episodes):
    _, st = episodes
    env = st["env"]
    q0, a0, target = st["qpos"][0][0], st["act"][0][0], st["targets"][0]
    other = np.asarray(env.cfg.center) + [0.0, -0.1]
    with render.ArmRenderer(env.arm, env.cfg, RCFG) as r:
        frames = r.episode(st["qpos"][0], st["act"][0], target, title=("g3",))
        here, there = r.frame(q0, a0, target), r.frame(q0, a0, other)
        px_here, px_there = r.to_pixel(target), r.to_pixel(other)
        rest = r.frame(q0, np.zeros(9), target)
        full = r.frame(q0, np.ones(9), target)
    steps = env.cfg.episode_steps
    assert frames.shape == (len(range(0, steps, 50)) + 1 + 2, 240, 320, 3)
    assert frames.dtype == np.uint8
    for f in frames:  # not blank: spread out, many colours
        assert f.std() > 10
        assert len(np.unique(f.reshape(-1, 3), axis=0)) > 50
    # The arm moves: later frames differ from the first in many pixels.
    changed = [(np.abs(f.astype(int) - frames[0]).max(-1) > 40).mean() for f in frames[1:]]
    assert max(changed) > 0.01, changed
    # The target marker is drawn where the camera projects the target: moving the target
    # changes pixels around its two projections only.
    rows, cols = np.nonzero(np.abs(here.astype(int) - there).max(-1) > 30)
    near = np.hypot(cols - px_here[0], rows - px_here[1]) < np.hypot(cols - px_there[0],
                                                                     rows - px_there[1])
    assert near.sum() > 5 and (~near).sum() > 5
    assert np.hypot(cols[near].mean() - px_here[0], rows[near].mean() - px_here[1]) < 1.5
    assert np.hypot(cols[~near] - px_there[0], rows[~near] - px_there[1]).max() < 6
    # Muscles are coloured by activation: red where all are fully on, hardly any at rest.
    def red(x):
        x = x.astype(int)
        return ((x[..., 0] > 180) & (x[..., 1] < 90) & (x[..., 2] < 90)).sum()

    assert red(full) > 200 and red(full) > 5 * red(rest)


def test_noise_burst_is_shown(episodes):
    _, st = episodes
    env = st["env"]
    with render.ArmRenderer(env.arm, env.cfg, RCFG) as r:
        calm = r.frame(st["qpos"][0][0], st["act"][0][0], st["targets"][0])
        burst = r.frame(st["qpos"][0][0], st["act"][0][0], st["targets"][0], burst=True)
    border = burst[:3].reshape(-1, 3)
    assert np.all(border == render.BURST_RGB) and not np.all(calm[:3].reshape(-1, 3) == 230)


def test_eval_cli_writes_a_video_that_reads_back(tmp_path, episodes):
    out = tmp_path / "ep.mp4"
    r = bounds.run([sys.executable, "-m", "bgcb_jax.eval", str(RUN), "--pairs", "2",
                    "--video", str(out), "--episodes", "1", "--video.frame-ms", "100",
                    "--video.hold-frames", "3", "--out", str(tmp_path / "eval")], 300)
    assert r.returncode == 0, r.stderr[-2000:]
    frames = render.read_video(out)
    steps = episodes[1]["env"].cfg.episode_steps
    assert frames.shape == (len(range(0, steps, 100)) + 1 + 3, 240, 320, 3)
    assert frames[0].std() > 10 and np.abs(frames[-1].astype(int) - frames[0]).mean() > 0.5
    assert f"wrote {out}: 1 episode, {len(frames)} frames 320x240" in r.stdout
    # The video alone: the first protocol's score is printed, nothing else is written.
    assert "pairs_2 " in r.stdout and not (tmp_path / "eval" / "results.json").exists()
    assert list((tmp_path / "eval").iterdir()) == []


def test_bare_video_name_lands_in_the_eval_folder_with_score(tmp_path, capsys, monkeypatch):
    """A bare name goes into --out; --score also writes the protocols' results; a GIF merges
    repeated frames, and the message counts the frames the file holds."""
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "eval"
    assert main([str(RUN), "--pairs", "2", "3", "--video", "ep.gif", "--episodes", "1",
                 "--video.frame-ms", "100", "--video.hold-frames", "3", "--score",
                 "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    held = len(render.read_video(out / "ep.gif"))
    assert held < 5 + 1 + 3  # the held last frames are one in the file
    assert f"1 episode, {held} frames ({5 + 1 + 3} rendered, repeats merged)" in printed
    results = (out / "results.json").read_text()
    assert '"pairs_2"' in results and '"pairs_3"' in results
    assert sorted(p.name for p in tmp_path.iterdir()) == ["eval"]


def test_gif_output(tmp_path, episodes):
    _, st = episodes
    env = st["env"]
    frames = render.render_episodes(env.arm, env.cfg, RenderConfig(frame_ms=100, hold_frames=0),
                                    st["qpos"], st["act"], st["targets"], st["noise_on"])
    path = render.write_video(tmp_path / "ep.gif", frames, fps=10)
    back = render.read_video(path)
    assert back.shape[1:3] == (240, 320) and back.shape[0] == len(frames) == 2 * 6


@pytest.mark.parametrize("args, field", [
    (["--video", "x.avi"], "video"),
    (["--video", "x.mp4", "--episodes", "3", "--pairs", "2"], "episodes"),
    (["--video", "x.mp4", "--video.width", "321"], "render.width"),
    (["--video", "x.gif", "--video.fps", "0"], "render.fps"),
])
def test_bad_video_options_exit_2(tmp_path, capsys, args, field):
    assert main([str(RUN), *args, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert field in err and "allowed" in err
    assert not list(tmp_path.iterdir()), "nothing is evaluated or written"


def test_no_gl_backend_exits_2_with_what_to_install(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    env["MUJOCO_GL"] = "glfw"
    r = bounds.run([sys.executable, "-m", "bgcb_jax.eval", str(RUN), "--pairs", "2",
                    "--video", str(tmp_path / "x.mp4"), "--out", str(tmp_path / "e")], 120,
                   env=env)
    assert r.returncode == 2, r.stderr[-2000:]
    assert "MUJOCO_GL" in r.stderr and "osmesa" in r.stderr and "glfw" in r.stderr
    assert not (tmp_path / "x.mp4").exists()


def test_bench_render_writes_its_tidy_rows_in_place_of_the_same_name(tmp_path):
    """``bench_render --tidy``: one throughput.csv row per measurement × quantity, with the
    device and host; a second run of the same name replaces its rows, other rows stay."""
    from experiments.bench import bench_render
    from experiments.tools import results_data

    table = tmp_path / "throughput.csv"
    results_data.write_csv(table, [{"study": "render", "name": "other", "case": "frame",
                                    "quantity": "min_ms", "value": 1.0}])
    args = ["--run", str(RUN), "--width", "64", "--height", "48", "--repeats", "1",
            "--tidy", str(table), "--name", "probe"]
    for _ in range(2):
        res = bench_render.main(args)
    rows = results_data.read_csv(table)
    mine = [r for r in rows if r["name"] == "probe"]
    assert {(r["case"], r["quantity"]) for r in mine} == {
        *((c, q) for c in ("frame", "frame_shadows") for q in ("min_ms", "median_ms", "frames")),
        ("text_only", "min_ms"), ("text_only", "median_ms")}
    assert len(mine) == 8 and len(rows) == 9
    frame = {r["quantity"]: r["value"] for r in mine if r["case"] == "frame"}
    assert frame["median_ms"] == res["frame"]["median_ms"] > 0 and frame["frames"] == 51
    assert {r["device"] for r in mine} == {res["hardware"]["jax_device"]}
    assert all("64x48" in r["note"] and r["date"] == res["date"] for r in mine)
