"""The cell a robot works in: where people cannot come from (issue 13).

Whatever a sensor does not observe may hold a person (:mod:`svcctl.core.perception.visibility`),
unless the cell rules it out: a wall, a fixed guard, a machine. A cell lists those regions as
polygons in the robot base frame; a pipeline names its cell (``cell = "open-floor"``, a bundled
name in ``profiles/cells/`` or a path) or declares it inline:

```toml
[cell]
name = "bench-against-wall"
[[cell.fences]]
name = "wall behind the robot"
polygon_xy_m = [[-0.25, -6.0], [-0.25, 6.0], [-6.0, 6.0], [-6.0, -6.0]]
```

A cell with no fences (``open-floor``) says a person may come from anywhere.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, model_validator

from ..files.loading import read_toml, resolve_path, validate


def points_in_polygon(xy: NDArray[np.float64], polygon: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Even-odd rule: which of the points (N, 2) lie inside the simple polygon (V, 2) (a fence's
    ``polygon_xy_m``; the grid's fenced cells, coverage's fence check and the campaign
    generator's routes all use this one test)."""
    x, y = xy[:, 0], xy[:, 1]
    inside = np.zeros(x.shape, dtype=bool)
    px, py = polygon[:, 0], polygon[:, 1]
    j = len(px) - 1
    for i in range(len(px)):
        xi, yi, xj, yj = px[i], py[i], px[j], py[j]
        crosses = (yi > y) != (yj > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            x_at = xi + (y - yi) * (xj - xi) / (yj - yi)
        inside ^= crosses & (x < x_at)
        j = i
    return inside


class Fence(BaseModel):
    """A region of the floor no person can come from (a wall, a fixed guard), base frame."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str = Field("", description="what it is, e.g. 'wall behind the robot'")
    polygon_xy_m: list[tuple[float, float]] = Field(
        min_length=3, description="simple polygon vertices in the robot base frame [m]"
    )

    @model_validator(mode="after")
    def _finite(self) -> Fence:
        if not np.all(np.isfinite(np.asarray(self.polygon_xy_m))):
            raise ValueError("polygon_xy_m must be finite")
        return self


class CellProfile(BaseModel):
    """A work cell: a name, where its layout comes from, and its fences."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str = Field(min_length=1)
    source: str = Field("", description="where the layout comes from (drawing, survey)")
    fences: tuple[Fence, ...] = Field((), description="floor regions no person can come from")


def parse_cell(data: dict[str, Any], file: str | Path | None = None) -> CellProfile:
    return validate(CellProfile, data, file)


def load_cell(path_or_name: str | Path) -> CellProfile:
    """Load a cell by bundled name (in ``profiles/cells/``) or by path."""
    path = resolve_path(path_or_name, "svcctl.profiles.cells", "cell")
    return parse_cell(read_toml(path), path)
