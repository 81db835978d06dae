"""Export files and folders get the usual modes under the user's umask (issue 11 item 1).

The export writes each file through a temporary (``tempfile.mkstemp``, mode 0600) and renames it
into place; the files must nevertheless end up ``0o666 & ~umask`` and the folder
``0o777 & ~umask``, as ``open(path, "w")`` and ``mkdir`` give.
"""

import os
import stat

import pytest

from harness.export import export_script

SCRIPT = """import numpy as np
import harness.robotarium as robotarium

r = robotarium.Robotarium(number_of_robots=2, show_figure=False, sim_in_real_time=False,
                          initial_conditions=np.array([[-0.5, 0.5], [0.0, 0.0], [0.0, 0.0]]))
for k in range(3):
    x = r.get_poses()
    r.set_velocities(np.arange(2), np.zeros((2, 2)))
    r.step()
r.call_at_scripts_end()
"""


def _modes(folder):
    return {p.name: stat.S_IMODE(p.stat().st_mode) for p in folder.rglob("*")}


@pytest.mark.parametrize(
    ("mask", "want_file", "want_dir"),
    [(0o022, 0o644, 0o755), (0o077, 0o600, 0o700), (0o027, 0o640, 0o750), (0o002, 0o664, 0o775)],
)
def test_export_modes_follow_the_umask(tmp_path, mask, want_file, want_dir):
    script = tmp_path / "still.py"
    script.write_text(SCRIPT)
    old = os.umask(mask)
    try:
        res = export_script(script, target="v1", out_dir=tmp_path / "nested" / "out")
        # the export leaves the process umask as it found it
        assert os.umask(mask) == mask
    finally:
        os.umask(old)
    modes = _modes(res.out_dir)
    assert set(modes) == {"MANIFEST.json", "main.py", "still-v1.zip", "testbed_record.py"}
    assert modes == dict.fromkeys(modes, want_file)
    assert stat.S_IMODE(res.out_dir.stat().st_mode) == want_dir
    assert stat.S_IMODE(res.out_dir.parent.stat().st_mode) == want_dir


def test_reexport_into_a_folder_gets_the_current_umask(tmp_path):
    """Replacing a previous export: the new files take the umask of the new export."""
    script = tmp_path / "still.py"
    script.write_text(SCRIPT)
    old = os.umask(0o077)
    try:
        export_script(script, target="v1", out_dir=tmp_path / "out")
        os.umask(0o022)
        res = export_script(script, target="v1", out_dir=tmp_path / "out")
    finally:
        os.umask(old)
    assert set(_modes(res.out_dir).values()) == {0o644}
