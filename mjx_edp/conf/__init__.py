"""Hydra configuration. The typed defaults live in `mjx_edp.run.config.RunConfig`; they are
registered here as the `base` node of Hydra's ConfigStore, so `config.yaml` and the `env/` and
`algo/` groups only select and override."""

from __future__ import annotations


def register_base() -> None:
    from hydra.core.config_store import ConfigStore

    from mjx_edp.run.config import RunConfig

    ConfigStore.instance().store(name="base", node=RunConfig().to_dict())
