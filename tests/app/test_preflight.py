"""``safenav up`` refuses a scenario that cannot run before any process starts."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import yaml

from app import preflight
from app.stack import Stack
from safenav.errors import MapError, SafenavError
from sim.fleet import fleet
from sim.scenario import SCENARIO_DIR, load_scenario

ROOM = SCENARIO_DIR / "fig1_room.yaml"


def _scenario(tmp_path: Path, **changes: object) -> Path:
    data = yaml.safe_load(ROOM.read_text())
    data.update(changes)
    p = tmp_path / "s.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


@pytest.mark.parametrize("path", sorted(SCENARIO_DIR.glob("*.yaml")), ids=lambda p: p.stem)
def test_every_shipped_scenario_passes(path: Path) -> None:
    scn = load_scenario(path)
    preflight.check(scn, fleet(scn))


@pytest.mark.parametrize(
    ("changes", "words"),
    [
        ({"goal": [50.0, 50.0]}, "goal (50, 50) is outside the map"),
        ({"start": [-1.0, 1.0]}, "start (-1, 1) is outside the map"),
        ({"goal": [0.1, 0.1]}, "goal (0.1, 0.1) is inside an obstacle"),
        # a goal walled in: a closed box of walls around it, free inside
        (
            {
                "goal": [8.8, 0.9],
                "map": {
                    **yaml.safe_load(ROOM.read_text())["map"],
                    "circles": [],
                    "polygons": [
                        [[7.5, 0.0], [7.7, 0.0], [7.7, 2.0], [7.5, 2.0]],
                        [[7.5, 1.8], [10.0, 1.8], [10.0, 2.0], [7.5, 2.0]],
                    ],
                },
            },
            "no path joins the start and the goal",
        ),
    ],
    ids=["goal-off-map", "start-off-map", "goal-in-obstacle", "goal-walled-in"],
)
def test_a_task_that_cannot_be_done_is_refused_with_its_reason(
    tmp_path: Path, changes: dict[str, object], words: str
) -> None:
    with pytest.raises(SafenavError, match=re.escape(words)) as info:
        Stack(_scenario(tmp_path, **changes), tmp_path / "out")
    assert "nothing started" in str(info.value)
    assert not (tmp_path / "out" / "logs").exists()  # no process was started


def _map_files(tmp_path: Path, image: bytes | None) -> Path:
    folder = tmp_path / "maps"
    folder.mkdir()
    (folder / "m.yaml").write_text(
        "image: m.pgm\nresolution: 0.05\norigin: [0.0, 0.0, 0.0]\n"
        "occupied_thresh: 0.65\nfree_thresh: 0.2\nnegate: 0\n"
    )
    if image is not None:
        (folder / "m.pgm").write_bytes(image)
    return folder / "m.yaml"


@pytest.mark.parametrize(
    ("image", "words"),
    [
        (None, "image: cannot read image file"),
        (b"", "image: empty file"),
        (b"\x89PNX not an image at all", "not a PGM or an image format Pillow reads"),
        (b"P5\n40 20\n255\n" + bytes(10), "unreadable PGM"),
    ],
    ids=["missing", "empty", "not-an-image", "truncated-pgm"],
)
def test_a_bad_map_image_is_refused_naming_the_file_before_anything_starts(
    tmp_path: Path, image: bytes | None, words: str
) -> None:
    yaml_path = _map_files(tmp_path, image)
    scn = _scenario(tmp_path, map={"file": str(yaml_path)}, start=[0.5, 0.5], goal=[1.5, 0.5])
    with pytest.raises(MapError, match=words) as info:
        Stack(scn, tmp_path / "out")
    assert str(yaml_path) in str(info.value)
    assert "BytesIO" not in str(info.value)
    assert not (tmp_path / "out" / "logs").exists()
