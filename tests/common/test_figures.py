"""common.figures: every PNG names the package version and closes its figure."""

from __future__ import annotations

import io

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from PIL import Image  # noqa: E402

from common.figures import png_bytes, save_png  # noqa: E402
from common.version import package_version  # noqa: E402


def _figure():
    fig, ax = plt.subplots(figsize=(2, 1.5))
    ax.plot([0, 1], [1, 0])
    return fig


def test_png_bytes_name_the_version_and_close_the_figure():
    fig = _figure()
    data = png_bytes(fig, dpi=50)
    assert not plt.fignum_exists(fig.number)
    img = Image.open(io.BytesIO(data))
    assert img.format == "PNG" and img.size == (100, 75)          # 2 x 1.5 in at 50 dpi
    assert img.text["Software"] == f"lidarcap-synth {package_version()}"
    assert png_bytes(_figure(), dpi=50) == data                     # same figure, same bytes


def test_save_png_writes_those_bytes_and_nothing_beside(tmp_path):
    path = save_png(_figure(), tmp_path / "a.png", dpi=50)
    assert path.read_bytes() == png_bytes(_figure(), dpi=50)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.png"]
