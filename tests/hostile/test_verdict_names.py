"""The verdict's figures draw split names as text: a split named like mathtext ('$$', '$^{$') stopped matplotlib
with a ValueError traceback (split names may hold '$': they are path components, not markup)."""

from __future__ import annotations

import warnings

import pytest

pytest.importorskip("matplotlib")

from lsi_tools.torch.verdict import _figures  # noqa: E402


@pytest.mark.parametrize("name", ["$$", "a$^{$b", "x" * 190 + "$"])
def test_verdict_figures_draw_any_split_name(name):
    per = {"methods": {"regressor (lstm)": {"position_m": [0.5, 2.0, None], "rotation_deg": [3.0, 40.0, None]},
                       "mean pose": {"position_m": [4.0, 4.0, 4.0], "rotation_deg": [90.0, 80.0, 100.0]}},
           "nearest_train_m": [0.1, 1.0, 3.0]}
    result = {"split": name, "control": name + "-control",
              "splits": {name: {"split": name, "per_image": per},
                         name + "-control": {"split": name + "-control", "per_image": per}}}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        figs = _figures(result)
    assert len(figs) == 2 and all(f["png_base64"].startswith("iVBOR") for f in figs)  # PNG signature in base64
