"""Checkpoint files of long trainings (GS, PPO): written atomically, read back only when they
belong to the same run."""

from __future__ import annotations

import os
import pickle
from pathlib import Path


def save_checkpoint(path: Path, state: dict) -> None:
    """Pickle ``state`` to ``path`` atomically (a temporary file in the same folder, then
    ``os.replace``): a crash leaves the previous checkpoint or the new one, never half of one.
    Tensors pickle as torch stores them, so GS and PPO states use the same file format."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    with open(tmp, "wb") as f:
        pickle.dump(state, f, protocol=pickle.HIGHEST_PROTOCOL)
    os.replace(tmp, path)


def load_checkpoint(path: Path, digest: str, who: str) -> dict | None:
    """The checkpoint at ``path`` if it exists, is readable and carries ``state["digest"] ==
    digest`` (the run it belongs to); otherwise None, with a note printed under ``who`` saying why
    (a damaged or foreign checkpoint is ignored, not fatal: training starts over)."""
    path = Path(path)
    if not path.is_file():
        return None
    try:
        with open(path, "rb") as f:
            state = pickle.load(f)
    except Exception as e:  # noqa: BLE001 - any unreadable file means: start over
        print(f"{who}: ignoring unreadable checkpoint {path} ({type(e).__name__}: {e})", flush=True)
        return None
    if not isinstance(state, dict) or state.get("digest") != digest:
        print(f"{who}: ignoring checkpoint {path}: it belongs to another run (config, seed, inputs)", flush=True)
        return None
    return state
