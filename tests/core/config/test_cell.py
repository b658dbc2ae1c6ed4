"""Cells: where people cannot come from (issue 13)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from svcctl.core.config.cell import load_cell, points_in_polygon
from svcctl.core.config.pipeline import resolve_pipeline
from svcctl.core.errors import ProfileInvalid


def test_points_in_polygon_even_odd() -> None:
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    pts = np.array([[0.5, 0.5], [1.5, 0.5], [-0.1, 0.2], [0.99, 0.01]])
    assert points_in_polygon(pts, square).tolist() == [True, False, False, True]
    # non-convex (an L), either winding: the notch is outside
    ell = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [1.0, 1.0], [1.0, 2.0], [0.0, 2.0]])
    pts = np.array([[0.5, 1.5], [1.5, 1.5], [1.5, 0.5], [2.5, 0.5]])
    for poly in (ell, ell[::-1]):
        assert points_in_polygon(pts, poly).tolist() == [True, False, True, False]


def test_the_bundled_cells() -> None:
    assert load_cell("open-floor").fences == ()
    wall, plate = load_cell("paper-cell").fences
    assert min(x for x, _ in wall.polygon_xy_m) < -0.15 <= max(x for x, _ in wall.polygon_xy_m)
    # the robot's base plate, around the base axis, against the wall
    assert plate.name == "robot base plate"
    xs, ys = zip(*plate.polygon_xy_m, strict=True)
    assert min(xs) == -0.15 < 0.0 < max(xs) < 0.2
    assert min(ys) < 0.0 < max(ys)
    assert resolve_pipeline(None).cell.name == "paper-cell"


def test_an_inline_cell_table_in_the_pipeline(tmp_path: Path) -> None:
    p = tmp_path / "pipe.toml"
    p.write_text(
        'name = "inline"\n[cell]\nname = "guarded"\n[[cell.fences]]\nname = "guard"\n'
        "polygon_xy_m = [[1.0, -1.0], [2.0, -1.0], [2.0, 1.0]]\n"
    )
    r = resolve_pipeline(p)
    assert r.cell.name == "guarded"
    assert r.cell.fences[0].polygon_xy_m[1] == (2.0, -1.0)


def test_a_fence_needs_three_vertices(tmp_path: Path) -> None:
    p = tmp_path / "bad.toml"
    p.write_text('name = "bad"\n[[fences]]\npolygon_xy_m = [[0.0, 0.0], [1.0, 0.0]]\n')
    with pytest.raises(ProfileInvalid, match=r"1 problem\(s\) in .*bad.toml") as exc:
        load_cell(p)
    (line,) = exc.value.lines()
    assert "fences" in line
    assert "polygon_xy_m" in line
    assert "at least 3" in line
