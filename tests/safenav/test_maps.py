"""Tests of safenav.maps: ROS map YAML/PGM loading/saving and rasterization."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import shapely
import yaml

from safenav.errors import MapError
from safenav.field import DistanceField
from safenav.maps import OccupancyMap, load_map_yaml, occupancy_from_polygons, save_map_yaml

GOOD = {
    "image": "m.pgm",
    "resolution": 0.05,
    "origin": [1.0, -2.0, 0.0],
    "negate": 0,
    "occupied_thresh": 0.65,
    "free_thresh": 0.196,
}


def _write_map(tmp_path: Path, image: np.ndarray, meta: dict[str, object] | None = None) -> Path:
    h, w = image.shape
    (tmp_path / "m.pgm").write_bytes(
        f"P5\n# comment\n{w} {h}\n255\n".encode() + image.astype(np.uint8).tobytes()
    )
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump(meta if meta is not None else GOOD))
    return path


def test_obstacle_at_the_top_of_the_image_is_at_max_y(tmp_path: Path) -> None:
    img = np.full((10, 20), 254, dtype=np.uint8)
    img[0, 3] = 0  # top row of the image
    img[9, 5] = 205  # bottom row: unknown
    occ = load_map_yaml(_write_map(tmp_path, img))
    assert occ.grid.shape == (10, 20)
    assert occ.grid[9, 3]  # row 9 = max y
    assert not occ.grid[0, 3]
    assert occ.unknown is not None
    assert occ.unknown[0, 5]
    assert occ.grid[0, 5]  # unknown is treated as occupied
    assert occ.bounds == pytest.approx((1.0, -2.0, 2.0, -1.5))
    assert occ.source == str(tmp_path / "m.yaml")
    # The field sees the obstacle near max y.
    f = DistanceField.from_map(occ)
    d, _ = f.query(1.0 + 3.5 * 0.05, -1.5 - 0.5 * 0.05)
    assert d < 0.0


def test_save_and_load_round_trip(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    grid = rng.random((33, 47)) < 0.2
    unknown = rng.random((33, 47)) < 0.05
    occ = OccupancyMap(
        grid=grid | unknown, resolution_m=0.1, origin_xy_m=(-3.25, 4.5), unknown=unknown
    )
    save_map_yaml(tmp_path / "out.yaml", occ)
    back = load_map_yaml(tmp_path / "out.yaml")
    assert np.array_equal(back.grid, occ.grid)
    assert back.unknown is not None
    assert np.array_equal(back.unknown, unknown)
    assert back.resolution_m == 0.1
    assert back.origin_xy_m == (-3.25, 4.5)
    assert not list(tmp_path.glob("*.tmp"))


def test_ascii_pgm_and_negate(tmp_path: Path) -> None:
    (tmp_path / "m.pgm").write_text("P2\n3 2\n15\n0 15 0\n15 15 0\n")
    meta = dict(GOOD, negate=1)
    (tmp_path / "m.yaml").write_text(yaml.safe_dump(meta))
    occ = load_map_yaml(tmp_path / "m.yaml")
    # negate: p = v / maxval, so 15 = occupied; bottom image row is grid row 0.
    assert occ.grid.tolist() == [[True, True, False], [False, True, False]]


def _bad(meta_change: dict[str, object], drop: str | None = None) -> dict[str, object]:
    meta = dict(GOOD, **meta_change)
    if drop:
        del meta[drop]
    return meta


@pytest.mark.parametrize(
    ("meta", "field"),
    [
        (_bad({}, drop="resolution"), "resolution"),
        (_bad({"resolution": 0.0}), "resolution"),
        (_bad({"resolution": "fine"}), "resolution"),
        (_bad({}, drop="image"), "image"),
        (_bad({"image": "nope.pgm"}), "image"),
        (_bad({}, drop="origin"), "origin"),
        (_bad({"origin": [0.0, 0.0]}), "origin"),
        (_bad({"origin": [0.0, 0.0, 0.5]}), "origin"),
        (_bad({"negate": 2}), "negate"),
        (_bad({"occupied_thresh": 1.5}), "occupied_thresh"),
        (_bad({}, drop="free_thresh"), "free_thresh"),
        (_bad({"free_thresh": 0.9}), "free_thresh"),
        (_bad({"mode": "fancy"}), "mode"),
    ],
)
def test_bad_yaml_raises_map_error_naming_file_and_field(
    tmp_path: Path, meta: dict[str, object], field: str
) -> None:
    path = _write_map(tmp_path, np.zeros((2, 2)), meta)
    with pytest.raises(MapError) as info:
        load_map_yaml(path)
    msg = str(info.value)
    assert str(path) in msg
    assert f": {field}:" in msg


def test_yaw_error_says_unsupported_and_shows_value(tmp_path: Path) -> None:
    path = _write_map(tmp_path, np.zeros((2, 2)), _bad({"origin": [0.0, 0.0, 0.5]}))
    with pytest.raises(MapError, match=r"yaw is unsupported \(got \[0\.0, 0\.0, 0\.5\]\)"):
        load_map_yaml(path)


def test_missing_file_and_unreadable_image_raise_map_error(tmp_path: Path) -> None:
    with pytest.raises(MapError, match=r"nope\.yaml: file: cannot read"):
        load_map_yaml(tmp_path / "nope.yaml")
    path = _write_map(tmp_path, np.zeros((4, 4)))
    (tmp_path / "m.pgm").write_bytes(b"P5\n4 4\n255\n" + b"\x00" * 5)
    with pytest.raises(MapError, match=r"m.yaml: image: unreadable PGM: truncated"):
        load_map_yaml(path)
    (tmp_path / "m.pgm").write_bytes(b"not an image at all")
    with pytest.raises(MapError, match=r"m.yaml: image: not a PGM or an image format Pillow reads"):
        load_map_yaml(path)
    (tmp_path / "m.yaml").write_text("- just\n- a list\n")
    with pytest.raises(MapError, match=r"m\.yaml: file: top level must be a mapping"):
        load_map_yaml(path)


def test_rasterization_is_conservative() -> None:
    poly = shapely.Polygon([(0.52, 0.51), (1.33, 0.6), (0.9, 1.41)])
    occ = occupancy_from_polygons([poly], bounds=(0.0, 0.0, 2.0, 2.0), resolution_m=0.1)
    assert occ.grid.shape == (20, 20)
    ii, jj = np.meshgrid(np.arange(20), np.arange(20), indexing="ij")
    boxes = shapely.box(jj * 0.1, ii * 0.1, (jj + 1) * 0.1, (ii + 1) * 0.1)
    expected = shapely.intersects(poly, boxes)
    assert np.array_equal(occ.grid, expected)
    # Every polygon point lies in an occupied cell.
    pts = shapely.get_coordinates(poly.segmentize(0.01))
    cells = np.floor(pts / 0.1).astype(int)
    assert occ.grid[cells[:, 1], cells[:, 0]].all()
