"""The commands' persistent compilation cache (bgcb_jax.compile_cache): where it goes, that a
tiny training run fills it, and that the flag and the variable turn it off.

The cache is chosen once per process, so every check that compiles runs in a subprocess with
its own directories (the environment of conftest.py is replaced, not inherited)."""

import dataclasses
import json
import os
import sys
from pathlib import Path

import bounds
import pytest
from tiny import TINY, tiny_flags

from bgcb_jax import compile_cache as cc

TINY_ARGS = tiny_flags(dataclasses.replace(TINY, total_env_steps=20, checkpoint_every=20))


def _env(**kw) -> dict:
    env = {k: v for k, v in os.environ.items()
           if k not in ("JAX_COMPILATION_CACHE_DIR", cc.ENV_VAR, "XDG_CACHE_HOME")}
    return {**env, "TQDM_DISABLE": "1", **{k: str(v) for k, v in kw.items()}}


def _files(d: Path) -> list[str]:
    return sorted(p.name for p in d.rglob("*") if p.is_file()) if d.exists() else []


@pytest.mark.parametrize("flag, disabled, environ, want", [
    (None, False, {}, "HOME/.cache/bgcb_jax/jax"),
    (None, False, {"XDG_CACHE_HOME": "/x"}, "/x/bgcb_jax/jax"),
    (None, False, {"JAX_COMPILATION_CACHE_DIR": "/j"}, "/j"),
    (None, False, {cc.ENV_VAR: "/b", "JAX_COMPILATION_CACHE_DIR": "/j"}, "/b"),
    (None, False, {cc.ENV_VAR: "OFF", "JAX_COMPILATION_CACHE_DIR": "/j"}, None),
    (None, False, {cc.ENV_VAR: "0"}, None),
    ("/f", False, {cc.ENV_VAR: "off"}, "/f"),
    ("/f", True, {cc.ENV_VAR: "/b"}, None),
    (None, True, {}, None),
])
def test_resolve_precedence(flag, disabled, environ, want):
    got = cc.resolve(flag, disabled, environ)
    if want is not None:
        want = Path(want.replace("HOME", str(Path.home())))
    assert got == want


def test_the_options_are_fields_of_the_commands():
    """``--compile-cache DIR`` / ``--no-compile-cache`` are fields of the train and eval
    options (CacheOptions), anywhere among the others; ``configure()`` applies them."""
    code = ("import json, sys, jax; from bgcb_jax import train; "
            "launch = train.parse(sys.argv[1:]); launch.cache.configure(); "
            "print(json.dumps([None if launch.cfg is None else launch.cfg.num_envs, "
            "jax.config.jax_enable_compilation_cache, jax.config.jax_compilation_cache_dir]))")

    def run(*argv, **env):
        r = bounds.run([sys.executable, "-c", code, *argv], 120, env=_env(**env))
        assert r.returncode == 0, r.stderr[-2000:]
        return json.loads(r.stdout.strip().splitlines()[-1])

    n, on, where = run("cpu", "--compile-cache", "/tmp/x", "--num-envs", "4")
    assert n == 4 and on and where == "/tmp/x"
    n, on, _ = run("--resume", "r", "--no-compile-cache", BGCB_COMPILE_CACHE="/tmp/y")
    assert n is None and not on
    _, on, _ = run(BGCB_COMPILE_CACHE="off", JAX_COMPILATION_CACHE_DIR="/tmp/z")
    assert not on

    from bgcb_jax import cli
    from bgcb_jax.config import ConfigError
    from bgcb_jax.eval import EvalArgs

    args = cli.parse(EvalArgs, ["runs/x", "--no-compile-cache"], "eval", None)
    assert args.cache == cc.CacheOptions(no_compile_cache=True)
    with pytest.raises(ConfigError, match="compile_cache"):
        cc.CacheOptions("/tmp/x", True).configure()


# ≈ 40 s: a whole train run; the flags and variable are tested without one
@pytest.mark.slow
def test_a_tiny_train_run_fills_the_cache(tmp_path):
    cache = tmp_path / "xdg" / "bgcb_jax" / "jax"  # the default place, under XDG_CACHE_HOME
    r = bounds.run([sys.executable, "-m", "bgcb_jax.train", *TINY_ARGS, "--run-dir",
                    str(tmp_path / "run")], 600, env=_env(XDG_CACHE_HOME=tmp_path / "xdg"))
    assert r.returncode == 0, r.stderr[-2000:]
    names = _files(cache)
    assert any(n.startswith("jit_chunk") for n in names), names  # the learner chunk


@pytest.mark.slow
@pytest.mark.parametrize("how", ["flag", "env"])
def test_flag_and_variable_leave_the_cache_empty(tmp_path, how):
    """A whole tiny run compiles with nothing written to any candidate directory."""
    dirs = {k: tmp_path / k for k in ("xdg", "bgcb", "jax")}
    env = {"XDG_CACHE_HOME": dirs["xdg"], "JAX_COMPILATION_CACHE_DIR": dirs["jax"],
           cc.ENV_VAR: dirs["bgcb"] if how == "flag" else "off"}
    extra = ["--no-compile-cache"] if how == "flag" else []
    r = bounds.run([sys.executable, "-m", "bgcb_jax.train", *TINY_ARGS, *extra,
                    "--run-dir", str(tmp_path / "run")], 600, env=_env(**env))
    assert r.returncode == 0, r.stderr[-2000:]
    assert (tmp_path / "run" / "checkpoints").is_dir()
    for d in dirs.values():
        assert _files(d) == [], d


def test_watch_counts_what_jax_reports_inside_it():
    """Watch counts JAX's read and write events inside its block only (the names JAX emits are
    checked by the train runs of test_chunk_loop, whose resume reads its chunk program)."""
    import jax

    with cc.Watch() as w:
        for event in (cc.HIT_EVENT, cc.HIT_EVENT, cc.WRITE_EVENT, "/jax/other"):
            jax.monitoring.record_event(event)
    jax.monitoring.record_event(cc.HIT_EVENT)
    assert (w.hits, w.written) == (2, 1) and w.seconds >= 0  # not the event after the block
    w.dir = Path("/c")
    assert w.summary() == "compile cache hit (2 read, 1 written in /c)"
    w.hits, w.dir = 0, None
    assert w.summary() == "compile cache off"
