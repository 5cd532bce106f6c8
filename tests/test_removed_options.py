"""Options that were measured, not kept and removed (docs/results.md, "Tried, measured,
dropped"): a config saved while they existed still loads where they are off, and is refused,
naming the option, where one was on (the code that ran it is gone)."""

from __future__ import annotations

import dataclasses

import pytest

from bgcb_jax import config as config_lib
from bgcb_jax.config import REMOVED, ConfigError

SECTIONS = {"": config_lib.TrainConfig, "env": config_lib.EnvConfig,
            "agent": config_lib.AgentConfig}


def _saved_with(section: str, values: dict) -> dict:
    d = config_lib.to_dict(config_lib.preset("cpu"))
    (d[section] if section else d).update(values)
    return d


@pytest.mark.parametrize("section", sorted(REMOVED))
def test_removed_fields_are_gone_and_load_when_off(section):
    removed = REMOVED[section]
    assert not set(removed) & {f.name for f in dataclasses.fields(SECTIONS[section])}
    off = {k: (v if v is not config_lib._ANY else 123.0) for k, v in removed.items()}
    assert config_lib.from_dict(_saved_with(section, off)) == config_lib.preset("cpu")


@pytest.mark.parametrize("section, name", [(s, n) for s, r in sorted(REMOVED.items())
                                           for n, v in r.items() if v is not config_lib._ANY])
def test_a_removed_option_that_was_on_is_refused_by_name(section, name):
    off = REMOVED[section][name]
    on = (not off) if isinstance(off, bool) else off + 2
    with pytest.raises(ConfigError, match=f"{section}.{name}" if section else name):
        config_lib.from_dict(_saved_with(section, {name: on}))
