"""Matplotlib figures as PNG files or bytes, each naming the package version.

The Software text chunk holds the package version instead of matplotlib's, so a figure
says which code drew it, and the same inputs give the same bytes.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

from common.atomic import atomic_path
from common.version import package_version


def png_bytes(fig: Any, **savefig_kw: Any) -> bytes:
    """`fig` as PNG bytes (savefig's options, e.g. dpi); the figure is closed."""
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    try:
        fig.savefig(buf, format="png", metadata={"Software": f"lidarcap-synth {package_version()}"}, **savefig_kw)
    finally:
        plt.close(fig)
    return buf.getvalue()


def save_png(fig: Any, path: str | Path, **savefig_kw: Any) -> Path:
    """`fig` written to `path` as a PNG, atomically; the figure is closed."""
    path = Path(path)
    data = png_bytes(fig, **savefig_kw)
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return path
