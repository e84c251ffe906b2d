"""exporters.vtk: the .pvd series read back with pyvista holds the run's frames and
values exactly (float64 written binary, so equality is exact); the stalk is PolyData
ParaView tubes and glyphs directly, with fixed segment ids and units; the real ParaView
renders the last frame with the stalk's pixels where they belong."""
import json
import subprocess

import numpy as np
import pytest
import pyvista as pv

from stalkdem.rotor import blade_edge
from exporters import ExportError, vtk
from conftest import default_run, require_program, run_program


def _block(reader, t):
    reader.set_active_time_value(t)
    m = reader.read()
    return m[0] if isinstance(m, pv.MultiBlock) else m


def _lines(mesh):
    """(n, 2) point ids of the line cells of a PolyData."""
    assert isinstance(mesh, pv.PolyData)
    cells = np.asarray(mesh.lines).reshape(-1, 3)
    assert np.all(cells[:, 0] == 2)
    return cells[:, 1:]


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    r = default_run()
    folder = vtk.write(r, tmp_path_factory.mktemp("vtk"))
    return r, folder


def test_series_frames_counts_and_values(exported):
    r, folder = exported
    assert folder.name == "vtk" and (folder / "stalk.pvd").is_file()
    reader = pv.get_reader(str(folder / "stalk.pvd"))
    times = np.asarray(reader.time_values)
    fr, model = r.frames, r.model
    assert len(times) == fr.time.shape[0]
    assert np.array_equal(times, fr.time)
    E = model.elements
    for i in range(len(times)):
        m = _block(reader, times[i])
        intact = fr.intact[i]
        # a run of elements per piece and final segment: one point more than elements
        final = vtk.final_segments(r.final.intact)
        held = np.zeros(E, bool)              # the piece held by the clamp
        if intact[0]:
            held[:int(np.argmin(np.append(intact[1:], False))) + 1] = True
        runs = 1 + int(np.count_nonzero(~intact[1:] | ((final[1:] != final[:-1])
                                                       & ~held[1:])))
        assert m.n_cells == E
        assert m.n_points == E + runs
        # element ends, independently of the writer: c -/+ l/2 t
        half = 0.5 * model.length[:, None] * fr.t[i]
        lower, upper = fr.c[i] - half, fr.c[i] + half
        conn = _lines(m)
        pts = np.asarray(m.points)
        ids = np.asarray(m.cell_data["element"])
        assert np.array_equal(ids, np.arange(E))
        for e in range(E):
            p1, p2 = pts[conn[e, 0]], pts[conn[e, 1]]
            if e == 0 or not intact[e]:     # a piece starts: the exact lower end
                assert np.array_equal(p1, lower[e])
            else:                            # a joint: mid-point of the two ends
                assert np.allclose(p1, 0.5 * (upper[e - 1] + lower[e]), rtol=0,
                                   atol=1e-15)
            if e == E - 1 or not intact[e + 1]:
                assert np.array_equal(p2, upper[e])
        assert np.array_equal(m.cell_data["joint_intact"], intact.astype(np.int32))
        assert np.array_equal(m.cell_data["velocity"], fr.v[i])
        assert np.array_equal(m.cell_data["angular_velocity"], fr.w[i])
        assert np.array_equal(m.point_data["radius"][conn[:, 0]], model.radius)
        node = np.asarray(m.point_data["node"])
        assert np.array_equal(node[conn[:, 0]], np.arange(E))
        assert np.array_equal(node[conn[:, 1]], np.arange(1, E + 1))
    # joint energy at the end equals the kernel's
    last = _block(reader, times[-1])
    U = r.frames.U_joint[len(times) - 1]
    assert np.allclose(last.cell_data["joint_energy"], U, rtol=1e-12, atol=1e-18)
    # segment ids at the end: the run's segments, in order along the stalk
    seg = np.asarray(last.cell_data["segment"])
    for k, p in enumerate(r.segments):
        assert np.all(seg[p.first:p.last + 1] == k)
    assert np.all(seg[:r.segments[0].first] == -1)      # the stub
    vel = np.asarray(last.point_data["velocity"])
    conn = _lines(last)
    e = r.segments[0].first
    half = 0.5 * model.length[e] * r.final.t[e]
    assert np.allclose(vel[conn[e, 0]], r.final.v[e] - np.cross(r.final.w[e], half),
                       rtol=1e-14, atol=1e-14)


def test_blades_series(exported):
    r, folder = exported
    reader = pv.get_reader(str(folder / "blades.pvd"))
    times = np.asarray(reader.time_values)
    assert np.array_equal(times, r.frames.time)
    nb = r.model.blades
    for i in (0, len(times) // 2, len(times) - 1):
        m = _block(reader, times[i])
        # a quadrilateral per blade: its edge, and the drawn width behind it
        assert m.n_cells == nb and m.n_points == 4 * nb
        faces = np.asarray(m.faces).reshape(nb, 5)
        assert np.all(faces[:, 0] == 4)
        pts = np.asarray(m.points)
        area = m.compute_cell_sizes(length=False, volume=False).cell_data["Area"]
        span = r.scene.rotor.radius - r.scene.rotor.hub_radius
        assert np.allclose(area, span * vtk.BLADE_WIDTH, rtol=1e-12)
        assert np.allclose(pts[:, 0], r.scene.rotor.shaft_x)      # in the blade plane
        for b in range(nb):
            e = blade_edge(r.model.rotor, b, float(times[i]))
            assert np.allclose(pts[4 * b], e[:3], rtol=0, atol=1e-15)
            assert np.allclose(pts[4 * b + 1], e[3:], rtol=0, atol=1e-15)
            # the width trails the edge: the edge's motion points from it to the edge
            t, dt = float(times[i]), 1e-7
            e2 = np.array(blade_edge(r.model.rotor, b, t + dt)[3:])
            ahead = (e2 - np.array(e[3:])) - r.scene.rotor.advance_speed * dt * \
                np.array([0.0, 0.0, 1.0])
            assert np.dot(pts[4 * b + 1] - pts[4 * b + 2], ahead) > 0


def test_failed_write_leaves_nothing_and_bad_path(tmp_path, monkeypatch):
    r = default_run()
    out = tmp_path / "out"
    good = vtk.write(r, out)
    names = sorted(p.name for p in good.iterdir())
    calls = {"n": 0}
    real = vtk._save

    def flaky(mesh, path):
        calls["n"] += 1
        if calls["n"] == 5:
            raise OSError(28, "No space left on device")
        return real(mesh, path)

    monkeypatch.setattr(vtk, "_save", flaky)
    with pytest.raises(ExportError, match="No space left"):
        vtk.write(r, out)
    monkeypatch.undo()
    assert sorted(p.name for p in good.iterdir()) == names      # previous output kept
    assert [p.name for p in out.iterdir()] == ["vtk"]           # no half-written folder
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(ExportError, match="file"):
        vtk.write(r, blocker)


def test_render_png_optional(tmp_path):
    """Rendering never fails the export: PNGs where VTK can render off-screen, else a
    note saying it was skipped."""
    r = default_run(0.003)
    folder = vtk.write(r, tmp_path, render_png=True)
    note = (folder / "render.txt").read_text()
    if "skipped" in note:
        assert not (folder / "png").exists()
    else:
        assert len(list((folder / "png").glob("frame_*.png"))) == r.frames.time.shape[0]


# ------------------------------------------------------------------ issue 13's defects
def test_segment_ids_fixed_for_the_whole_run(exported):
    """An element's segment id is the index of the segment it ends in (summary.json's
    order) in every frame where it is free, -1 while the clamp holds it; it never
    changes from frame to frame (it used to be renumbered every frame)."""
    r, folder = exported
    summary = r.summary()["segments"]
    final = np.full(r.model.elements, -1)
    for k, s in enumerate(summary):
        final[s["first_element"]:s["first_element"] + s["elements"]] = k
    reader = pv.get_reader(str(folder / "stalk.pvd"))
    times = np.asarray(reader.time_values)
    seen = {}
    for i, t in enumerate(times):
        m = _block(reader, t)
        seg = np.asarray(m.cell_data["segment"])
        intact = r.frames.intact[i]
        held = np.zeros_like(intact)
        if intact[0]:
            held[:int(np.argmin(np.append(intact[1:], False))) + 1] = True
        assert np.array_equal(seg[held], np.full(held.sum(), -1))
        assert np.array_equal(seg[~held], final[~held]), i
        # points carry their element's id: one segment per line's two points
        pseg = np.asarray(m.point_data["segment"])
        conn = _lines(m)
        assert np.array_equal(pseg[conn[:, 0]], seg) and np.array_equal(pseg[conn[:, 1]],
                                                                        seg)
        for e in np.flatnonzero(~held):
            seen.setdefault(int(e), set()).add(int(seg[e]))
    assert seen and all(len(v) == 1 for v in seen.values())
    # early cuts are seen in many frames: the ids were stable over them
    assert np.count_nonzero(~r.frames.intact[:, 1:].all(1)) > 10


def test_units_in_field_data(exported):
    r, folder = exported
    for name, n in (("stalk", r.frames.time.shape[0]), ("blades", r.frames.time.shape[0])):
        reader = pv.get_reader(str(folder / f"{name}.pvd"))
        for i in (0, n - 1):
            m = _block(reader, reader.time_values[i])
            fd = m.field_data
            assert fd["TimeValue"][0] == r.frames.time[i]
            assert list(fd["length_unit"]) == ["m"] and list(fd["time_unit"]) == ["s"]
            for arr in list(m.point_data) + list(m.cell_data):
                if arr.startswith("vtk"):
                    continue
                assert list(fd[f"{arr}_unit"]) == [vtk.UNITS[arr]], arr
    m = _block(pv.get_reader(str(folder / "stalk.pvd")), r.frames.time[-1])
    assert list(m.field_data["radius_unit"]) == ["m"]
    assert list(m.field_data["velocity_unit"]) == ["m/s"]
    assert list(m.field_data["joint_energy_unit"]) == ["J"]


PVBATCH_CHECK = r"""
import json, sys
from paraview.simple import Glyph, PVDReader, Tube
from paraview import servermanager as sm
r = PVDReader(FileName=sys.argv[1])
t = r.TimestepValues[-1]
r.UpdatePipeline(t)
kind = sm.Fetch(r).GetBlock(0).GetClassName() if sm.Fetch(r).IsA("vtkMultiBlockDataSet") \
    else sm.Fetch(r).GetClassName()
tube = Tube(Input=r)
tube.Scalars = ["POINTS", "radius"]
tube.VaryRadius = "By Absolute Scalar"
tube.NumberofSides = 12
tube.UpdatePipeline(t)
g = Glyph(Input=r, GlyphType="Sphere")
g.ScaleArray = ["POINTS", "radius"]
g.ScaleFactor = 2.0
g.GlyphMode = "All Points"
g.UpdatePipeline(t)
info = r.GetDataInformation()
print("RESULT " + json.dumps({
    "kind": kind, "points": info.GetNumberOfPoints(),
    "tube_points": tube.GetDataInformation().GetNumberOfPoints(),
    "tube_bounds": tube.GetDataInformation().GetBounds(),
    "glyph_points": g.GetDataInformation().GetNumberOfPoints(),
    "glyph_bounds": g.GetDataInformation().GetBounds(),
    "bounds": info.GetBounds()}))
"""


def _pvbatch(args, cwd, timeout=180):
    exe = require_program("pvbatch")
    xvfb = require_program("xvfb-run")
    p = run_program([xvfb, "-a", exe, *args], cwd=cwd, timeout=timeout)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    return p


def test_paraview_tubes_and_glyphs_the_stalk_directly(exported, tmp_path):
    """ParaView reads the stalk as PolyData, Tube takes it with its radius array (it
    refused the old unstructured grid: "vtkPolyData is required") and Glyph draws every
    node."""
    r, folder = exported
    script = tmp_path / "check.py"
    script.write_text(PVBATCH_CHECK)
    p = _pvbatch([str(script), str(folder / "stalk.pvd")], cwd=tmp_path)
    res = json.loads(p.stdout.split("RESULT ", 1)[1].splitlines()[0])
    assert res["kind"] == "vtkPolyData"
    rad = r.scene.stalk.outer_radius
    # the stalk lies in x = 0 +- a hair: the tubes are one radius thick about it
    assert res["tube_points"] >= 12 * res["points"]
    assert res["tube_bounds"][0] == pytest.approx(res["bounds"][0] - rad, abs=1e-6 * rad)
    assert res["tube_bounds"][1] == pytest.approx(res["bounds"][1] + rad, abs=1e-6 * rad)
    assert res["glyph_points"] > 20 * res["points"]
    assert res["glyph_bounds"][1] - res["glyph_bounds"][0] == pytest.approx(
        res["bounds"][1] - res["bounds"][0] + 2 * rad, rel=0.05)   # a polygonal sphere


#: the screenshot's size: twice the script's default, since with the passive law's run
#: at 0.012 s the segments have flown over a 0.67 m high view, where a node's disc is
#: only 3 px in radius at 1200 x 800 and its anti-aliased rim leaves 0.34 of its area
#: in the exact colour [measured; 0.51 at 2400 x 1600, the segments' tubes 0.74-0.87]
SIZE = ("2400", "1600")


def test_open_in_paraview_renders_the_last_frame(tmp_path):
    """The written open_in_paraview.py, run by the real ParaView (xvfb-run -a pvbatch),
    draws every segment as a tube of the stalk's thickness in its colour, the nodes as
    spheres and the blades as surfaces of their width: each counted in pixels of its
    known (unlit) colour against the area it covers."""
    r = default_run(0.012)
    folder = vtk.write(r, tmp_path)
    png = tmp_path / "last.png"
    _pvbatch([str(folder / vtk.SCRIPT), "--screenshot", str(png), "--flat", "--size",
              *SIZE], cwd=folder)
    view = json.loads((tmp_path / "last.png.json").read_text())
    assert view["image_size"] == [int(x) for x in SIZE]
    assert view["time_s"] == pytest.approx(r.frames.time[-1])
    W, H = view["image_size"]
    img = np.asarray(pv.read(str(png)).point_data.active_scalars)[:, :3].reshape(H, W, 3)
    px = view["view_height_m"] / H                         # m per pixel
    rad = r.scene.stalk.outer_radius
    assert 2 * rad / px > 4                                # a tube is several pixels wide

    def count(color):
        return int(np.all(np.abs(img.astype(int) - np.round(np.array(color) * 255)) <= 1,
                          axis=-1).sum())

    m = _block(pv.get_reader(str(folder / "stalk.pvd")), r.frames.time[-1])
    conn = _lines(m)
    pts = np.asarray(m.points)
    seg = np.asarray(m.cell_data["segment"])
    assert count(view["background"]) > 0.5 * W * H
    for k in range(-1, len(r.segments)):
        color = view["stub_color"] if k < 0 else view["segment_colors"][k % 9]
        sel = conn[seg == k]
        # its length as seen (the y-z plane), in pixels, times the tube's width
        length = np.linalg.norm((pts[sel[:, 1]] - pts[sel[:, 0]])[:, 1:], axis=1).sum()
        area = length * 2 * rad / px ** 2
        n = count(color)
        assert 0.5 * area < n < 1.3 * area, (k, n, area)
    nodes = np.unique(np.round(pts[:, 1:] / (0.5 * rad)), axis=0).shape[0]
    disc = np.pi * (vtk.NODE_SCALE * rad / px) ** 2
    assert 0.4 * nodes * disc < count(view["node_color"]) < 1.3 * nodes * disc
    span = r.scene.rotor.radius - r.scene.rotor.hub_radius
    blade = r.model.blades * span * vtk.BLADE_WIDTH / px ** 2
    assert 0.8 * blade < count(view["blade_color"]) < 1.1 * blade


# ------------------------------------------------------------------ a crop
def test_crop_series(crop_run, tmp_path):
    """The real crop as one series: its steps are every stalk's frame times (crop
    time); at each, every stalk shows its latest frame (its first before it starts),
    placed at its origin, its segments numbered over the crop, stalk by stalk."""
    res = crop_run.results
    S, E = len(res), res[0].model.elements
    first = np.cumsum([0] + [len(r.segments) for r in res])
    folder = vtk.write(crop_run, tmp_path)
    reader = pv.get_reader(str(folder / "stalk.pvd"))
    times = np.asarray(reader.time_values)
    expect = np.unique(np.concatenate([r.frames.time + r.time_origin for r in res]))
    expect = expect[np.concatenate([[True], np.diff(expect) > vtk.SAME_TIME])]
    assert len(times) == len(expect) > S
    assert np.allclose(times, expect, rtol=0, atol=1e-15)
    for t in (times[0], times[len(times) // 2], times[-1]):
        m = _block(reader, t)
        assert m.n_cells == S * E
        stalk = np.asarray(m.cell_data["stalk"])
        seg = np.asarray(m.cell_data["segment"])
        assert np.array_equal(stalk, np.repeat(np.arange(S), E))
        for k, r in enumerate(res):
            # stalk k at its latest frame at crop time t, moved to its origin
            fr = r.frames
            i = max(0, int(np.searchsorted(fr.time, t - r.time_origin + 1e-12,
                                           side="right")) - 1)
            half = 0.5 * r.model.length[:, None] * fr.t[i]
            lower = fr.c[i] - half + r.origin
            conn = _lines(m)[stalk == k]
            assert np.array_equal(np.asarray(m.points)[conn[0, 0]], lower[0])
            mine = seg[stalk == k]
            free = mine >= 0
            assert np.all((mine[free] >= first[k]) & (mine[free] < first[k + 1]))
    last = _block(reader, times[-1])
    assert sorted(set(np.asarray(last.cell_data["segment"])) - {-1}) == \
        list(range(first[-1]))
    text = (folder / vtk.SCRIPT).read_text()
    assert f"SEGMENTS = {first[-1]}" in text
