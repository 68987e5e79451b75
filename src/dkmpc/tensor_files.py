"""Reading safetensors files (the model and residual files): one reader, with the errors a user reads."""

from __future__ import annotations

import os
from pathlib import Path

from safetensors import safe_open

from dkmpc.errors import ModelFileError


def read_safetensors(path: str | os.PathLike, framework: str, what: str) -> tuple[dict[str, str], dict]:
    """``(header metadata, {name: array})`` of a safetensors file (``framework``: ``"pt"`` or ``"numpy"``).

    Raises:
        ModelFileError: ``path`` is missing, a folder or not a regular file, or not a readable
            safetensors file; ``what`` names the file in the message ("model file").
    """
    path = Path(path)
    if not path.is_file():
        why = (
            f"is a folder, not a {what}"
            if path.is_dir()
            else "not a regular file (a FIFO, device or socket)"
            if path.exists()
            else f"no such {what}"
        )
        raise ModelFileError(f"{path}: {why}")
    try:
        with safe_open(str(path), framework=framework) as f:
            header = f.metadata() or {}
            arrays = {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118 (safe_open is not iterable)
    except Exception as exc:  # safetensors raises its own errors on garbage or truncation
        raise ModelFileError(f"{path}: not a readable {what} ({type(exc).__name__}: {exc})") from None
    return header, arrays
