"""bakefarm.error_preview: the stated relative error per texel and its preview."""

from __future__ import annotations

import numpy as np
import OpenImageIO as oiio
import pytest

from bakefarm.error_preview import relative_error, write_error_preview_png
from bakefarm.slices import LevelImage


def _irradiance(size=4):
    values = np.full((size, size, 3), 2.0, np.float32)
    stats = {f"se.{c}": np.full((size, size), 0.02, np.float32) for c in "RGB"}
    stats["se.G"][0, 0] = 0.2  # 10 % on G
    values[1, 1] = 0.0  # no light: no relative error
    filled = np.zeros((size, size), bool)
    filled[2, 2] = True
    return LevelImage("irradiance", 0, size, values, np.ones((size, size), np.float32), stats, filled=filled)


def test_relative_error_is_the_luminance_weighted_error_over_the_luminance():
    rel = relative_error(_irradiance())
    assert rel[3, 3] == pytest.approx(0.01)
    assert rel[0, 0] == pytest.approx((0.2126 * 0.02 + 0.7152 * 0.2 + 0.0722 * 0.02) / 2.0)
    assert np.isnan(rel[1, 1]) and np.isnan(rel[2, 2])  # no light; filled from neighbours


def test_ao_error_and_height_has_none():
    img = LevelImage("ao", 0, 2, np.full((2, 2, 1), 0.5, np.float32), np.ones((2, 2), np.float32),
                     {"se.Y": np.full((2, 2), 0.005, np.float32)})
    assert relative_error(img) == pytest.approx(np.full((2, 2), 0.01))
    with pytest.raises(ValueError, match="height has no error"):
        relative_error(LevelImage("height", 0, 2, np.zeros((2, 2, 1), np.float32), np.ones((2, 2), np.float32)))


def test_preview_is_a_fixed_log_scale_and_is_deterministic(tmp_path):
    a = write_error_preview_png(tmp_path / "a.png", _irradiance())
    b = write_error_preview_png(tmp_path / "b.png", _irradiance())
    assert a.read_bytes() == b.read_bytes()
    pix = np.asarray(oiio.ImageBuf(str(a)).get_pixels(oiio.UINT8))
    assert pix.shape == (256, 256, 3)  # enlarged to 256 px like the other previews
    f = 256 // 4
    assert abs(int(pix[3 * f, 3 * f, 0]) - 128) <= 1  # 1 %: the middle of 0.1 % .. 10 % (log scale)
    assert tuple(pix[2 * f, 2 * f]) == (40, 70, 160)  # filled: no value
