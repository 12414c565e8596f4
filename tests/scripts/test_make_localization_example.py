"""The shipped example is exactly what the generator script makes, and says it is synthetic."""

from __future__ import annotations

from pathlib import Path

from tests.scripts.generator import load_script

ROOT = Path(__file__).resolve().parents[2]


def test_generator_reproduces_the_shipped_files(tmp_path: Path) -> None:
    mod = load_script("make_localization_example")
    assert mod.main(["--out", str(tmp_path)]) == 0
    for name in ("groundtruth.tum", "estimate.tum"):
        made = (tmp_path / name).read_text()
        shipped = (ROOT / "sim" / "data" / "localization" / name).read_text()
        assert made == shipped
        assert made.startswith("# SYNTHETIC")
