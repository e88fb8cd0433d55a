"""Stage ``target``: build the procedural spacecraft and write its mesh, part labels, materials
and ``target.json`` (characteristic span D)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from splatrl.target.spacecraft import TargetConfig, build_target, save_target

CONFIG_FILE = "config.json"  # the target settings it was built with


def run(cfg: dict, inputs: dict, out: Path) -> None:
    """Stage ``target``: build the spacecraft from ``cfg["target"]`` and write it to ``out``."""
    tcfg = TargetConfig.from_dict(cfg["target"])
    target = build_target(tcfg)
    save_target(target, Path(out))
    (Path(out) / CONFIG_FILE).write_text(json.dumps(dataclasses.asdict(tcfg), indent=2))
