"""The VTK snapshot series: a .pvd collection valid after every snapshot, carrying the simulated times."""

import xml.etree.ElementTree as ET

import meshio
import numpy as np

from sweeps.vtk_series import VtkSeries, read_pvd


def _pvd_times_and_files(path):
    root = ET.parse(path).getroot()  # well-formed XML or this raises
    assert root.tag == "VTKFile" and root.get("type") == "Collection"
    ds = list(root.find("Collection"))
    return [float(d.get("timestep")) for d in ds], [d.get("file") for d in ds]


def test_collection_lists_every_snapshot_with_its_time(tmp_path):
    rng = np.random.default_rng(0)
    series = VtkSeries(tmp_path / "vtk")
    times = [0.1, 0.2, 0.30000000000000004, 0.45]
    for k, t in enumerate(times):
        pts = rng.uniform(0, 1, (10 + k, 3))
        series.write(t, pts, {"radius": np.full(len(pts), 0.002), "tag": np.arange(len(pts), dtype=np.int32)})
        ts, files = _pvd_times_and_files(tmp_path / "vtk" / "particles.pvd")  # valid after each snapshot
        assert ts == times[: k + 1]
        assert all((tmp_path / "vtk" / f).exists() for f in files)
    m = meshio.read(tmp_path / "vtk" / files[-1])
    assert len(m.points) == 13 and np.allclose(m.point_data["radius"], 0.002)
    assert not list((tmp_path / "vtk").glob(".*"))  # no temporary files left


def test_truncate_drops_later_snapshots_and_a_new_series_continues(tmp_path):
    series = VtkSeries(tmp_path)
    for t in (0.1, 0.2, 0.3):
        series.write(t, np.zeros((2, 3)), {"radius": np.ones(2)})
    again = VtkSeries(tmp_path)  # a resumed run reads the collection back
    assert again.entries == read_pvd(tmp_path / "particles.pvd")
    again.truncate(0.2)
    assert not (tmp_path / "particles_00002.vtu").exists()
    again.write(0.25, np.zeros((3, 3)), {"radius": np.ones(3)})
    ts, files = _pvd_times_and_files(tmp_path / "particles.pvd")
    assert ts == [0.1, 0.2, 0.25] and files[-1] == "particles_00002.vtu"
    assert len(meshio.read(tmp_path / files[-1]).points) == 3
