"""The shipped synthetic Nav2 recording and map are what the generator script makes."""

from __future__ import annotations

from pathlib import Path

from mcap.reader import make_reader

from tests.scripts.generator import load_script

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "sim" / "data" / "nav2"


def _messages(path: Path) -> list[tuple[str, int, bytes]]:
    with path.open("rb") as fh:
        return [(c.topic, m.log_time, m.data) for _s, c, m in make_reader(fh).iter_messages()]


def test_generator_reproduces_the_shipped_files(tmp_path: Path) -> None:
    mod = load_script("make_nav2_example")
    assert mod.main(["--out", str(tmp_path)]) == 0
    # compared message by message: the compressed bytes may differ between zstd versions
    assert _messages(tmp_path / mod.BAG_NAME) == _messages(SHIPPED / mod.BAG_NAME)
    for name in ("map.yaml", "map.pgm"):
        assert (tmp_path / name).read_bytes() == (SHIPPED / name).read_bytes()
    assert "synthetic" in (mod.__doc__ or "").lower()
