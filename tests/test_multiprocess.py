"""Past one host: the train command as several processes joined by ``jax.distributed``."""

from tiny import TINY

from bgcb_jax.training import checkpoint, runner


def test_a_signal_to_another_process_stops_this_one_at_the_same_chunk(tmp_path, monkeypatch,
                                                                      capsys):
    """The runner acts on what any process saw: with another process signalled from its
    first chunk on (and none here), this one saves and stops at that chunk too."""
    def with_another_signalled(**flags):
        return {**flags, "signal": True} if "signal" in flags else flags

    monkeypatch.setattr(runner.sharding, "any_process", with_another_signalled)
    run = tmp_path / "run"
    runner.run(TINY, run, progress=False, tensorboard=False)
    assert [r["chunk"] for r in runner.read_jsonl(run / runner.METRICS)] == [1]
    assert checkpoint.all_steps(run) == [1]
    assert "stopped by signal" in capsys.readouterr().out
