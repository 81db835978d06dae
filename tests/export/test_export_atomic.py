"""An interrupted export never leaves a folder that looks like a complete export.

Every file is written through a temporary and ``os.replace``; MANIFEST.json (which names the zip
and the files) is written last, after the zip, and is the first file removed when a previous
export in the folder is replaced.
"""

import zipfile

import pytest

from harness.export import export_script

SCRIPT = """import numpy as np
import harness.robotarium as robotarium

r = robotarium.Robotarium(number_of_robots=2, show_figure=False, sim_in_real_time=False,
                          initial_conditions=np.array([[-0.5, 0.5], [0.0, 0.0], [0.0, 0.0]]))
for k in range(5):
    x = r.get_poses()
    r.set_velocities(np.arange(2), np.zeros((2, 2)))
    r.step()
r.call_at_scripts_end()
"""


def _export(tmp_path):
    script = tmp_path / "still.py"
    script.write_text(SCRIPT)
    return export_script(script, target="v1", out_dir=tmp_path / "out")


def test_complete_export_has_manifest_zip_and_no_temporaries(tmp_path):
    res = _export(tmp_path)
    names = sorted(p.name for p in res.out_dir.iterdir())
    assert names == ["MANIFEST.json", "main.py", "still-v1.zip", "testbed_record.py"]
    with zipfile.ZipFile(res.zip_path) as zf:
        assert zf.read("main.py").decode() == (res.out_dir / "main.py").read_text()


def test_export_interrupted_while_zipping_leaves_no_manifest_and_no_zip(tmp_path, monkeypatch):
    _export(tmp_path)  # a complete previous export in the folder, replaced below

    def interrupted(self, *args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(zipfile.ZipFile, "writestr", interrupted)
    with pytest.raises(KeyboardInterrupt):
        _export(tmp_path)
    names = sorted(p.name for p in (tmp_path / "out").iterdir())
    assert names == ["main.py", "testbed_record.py"]  # no MANIFEST.json, zip or temporaries
