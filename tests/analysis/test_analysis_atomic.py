"""analysis.atomic: a file is replaced whole or not at all; no temporaries are left behind."""

import pytest

from analysis.atomic import atomic_write, write_text


def test_write_text_replaces_the_file(tmp_path):
    path = tmp_path / "report.md"
    path.write_text("old")
    write_text(path, "new ✓")
    assert path.read_text(encoding="utf-8") == "new ✓"
    assert [p.name for p in tmp_path.iterdir()] == ["report.md"]


def test_interrupted_write_keeps_the_old_file_and_no_temporary(tmp_path):
    path = tmp_path / "metrics.json"
    path.write_text('{"complete": true}')

    def half_then_interrupt(fh):
        fh.write(b'{"compl')
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomic_write(path, half_then_interrupt)
    assert path.read_text() == '{"complete": true}'
    assert [p.name for p in tmp_path.iterdir()] == ["metrics.json"]
