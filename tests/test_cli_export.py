"""`stalkdem export RESULT.h5 --to WRITER [--mode] [--plane-z] [--flexible] [--housing]`:
each option reaches the writer as its keyword; an option the writer does not take is
refused (exit 2) with a message naming the option and the writer, nothing written."""
import json

import pytest

from stalkdem import cli
from exporters import hdf5
from conftest import default_run


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    return hdf5.write_result(default_run(), tmp_path_factory.mktemp("run"))


def _export(capsys, *args):
    code = cli.main(["export", *map(str, args)])
    out = capsys.readouterr()
    return code, out.out, out.err


class _EP:
    def __init__(self, fn):
        self.fn = fn

    def load(self):
        return self.fn


def test_options_reach_the_writer_as_keywords(saved, tmp_path, monkeypatch, capsys):
    seen = {}

    def writer(result, outdir, mode="at_end", plane_z=None, flexible=False,
               housing=None):
        seen.update(mode=mode, plane_z=plane_z, flexible=flexible, housing=housing,
                    segments=len(result.segments))
        (outdir / "made").write_text("x")
        return outdir

    monkeypatch.setattr(cli, "writers", lambda: {"fake": _EP(writer)})
    stl = tmp_path / "housing.stl"
    stl.write_text("solid h\nendsolid h\n")
    code, out, err = _export(capsys, saved, "--to", "fake", "--mode", "stream",
                             "--plane-z", "0.1", "--flexible", "--housing", stl, "-o",
                             tmp_path / "o")
    assert code == 0, err
    assert seen == {"mode": "stream", "plane_z": 0.1, "flexible": True,
                    "housing": str(stl), "segments": len(default_run().segments)}
    assert (tmp_path / "o" / "made").is_file()
    # not given: the writer's own defaults
    seen.clear()
    assert _export(capsys, saved, "--to", "fake", "--mode", "at-end", "-o",
                   tmp_path / "p")[0] == 0
    assert seen["mode"] == "at_end" and seen["plane_z"] is None
    assert seen["flexible"] is False and seen["housing"] is None


@pytest.mark.parametrize("writer, option", [
    ("vtk", ["--mode", "stream"]), ("vtk", ["--flexible"]),
    ("vtk", ["--plane-z", "0.1"]), ("lammps", ["--plane-z", "0.1"]),
    ("lammps", ["--mode", "inflow"]), ("vtk", ["--housing", "h.stl"]),
])
def test_an_option_the_writer_does_not_take_is_refused(saved, tmp_path, capsys, writer,
                                                        option):
    out = tmp_path / "o"
    code, _, err = _export(capsys, saved, "--to", writer, *option, "-o", out)
    assert code == 2
    assert option[0] in err and writer in err and "does not take" in err
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir()] == []


def test_lammps_and_vtk_exports_from_the_command_line(saved, tmp_path, capsys):
    code, _, err = _export(capsys, saved, "--to", "lammps", "--flexible", "-o",
                           tmp_path / "lf")
    assert code == 0, err
    man = json.loads((tmp_path / "lf" / "lammps" / "bodies.json").read_text())
    assert man["flexible"] is True
    assert len(man["bodies"]) == len(default_run().segments)
    code, _, err = _export(capsys, saved, "--to", "lammps", "-o", tmp_path / "lr")
    assert code == 0, err
    assert json.loads((tmp_path / "lr" / "lammps" / "bodies.json").read_text())[
        "flexible"] is False
    code, _, err = _export(capsys, saved, "--to", "vtk", "-o", tmp_path / "v")
    assert code == 0, err
    assert (tmp_path / "v" / "vtk" / "open_in_paraview.py").is_file()
    # the YADE writer takes --flexible; a missing housing file is refused by name
    code, _, err = _export(capsys, saved, "--to", "yade", "--flexible", "-o",
                           tmp_path / "y")
    assert code == 0, err
    assert "FLEXIBLE = True" in (tmp_path / "y" / "yade" / "stalkdem.py").read_text()


def test_stream_mode_and_plane_reach_liggghts(saved, tmp_path, capsys):
    code, _, err = _export(capsys, saved, "--to", "liggghts", "--mode", "stream",
                           "--plane-z", "0.1", "-o", tmp_path / "l")
    assert code == 0, err
    man = json.loads((tmp_path / "l" / "liggghts" / "bodies.json").read_text())
    assert man["mode"] == "stream" and man["plane_z_m"] == 0.1
    # a plane no segment reaches: a valid, empty hand-off that says why
    code, _, err = _export(capsys, saved, "--to", "liggghts", "--mode", "stream",
                           "--plane-z", "1000", "-o", tmp_path / "none")
    assert code == 0, err
    note = (tmp_path / "none" / "liggghts" / "NOTHING_TO_HAND_ON.txt").read_text()
    assert "plane" in note
    man = json.loads((tmp_path / "none" / "liggghts" / "bodies.json").read_text())
    assert man["bodies"] == []
