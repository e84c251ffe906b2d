"""exporters.hdf5: the whole result in result.h5 and back, bit for bit; resuming a run
from a saved frame; writing is all or nothing."""
import dataclasses
import functools

import h5py
import numpy as np
import pytest

import stalkdem
from stalkdem import layout as L
from exporters import ExportError, hdf5
from conftest import (assert_results_equal, default_run, extras_scene)

def test_round_trip_default_bit_for_bit(tmp_path):
    r = default_run()
    path = hdf5.write_result(r, tmp_path / "out")
    assert path == (tmp_path / "out" / "result.h5").absolute()
    back = hdf5.read_result(path)
    assert_results_equal(r, back)
    # the folder form reads too
    assert_results_equal(r, hdf5.read_result(tmp_path / "out"))
    assert [p.name for p in (tmp_path / "out").iterdir()] == ["result.h5"]


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_round_trip_scene_extras_and_incomplete_run(tmp_path):
    r = stalkdem.simulate(extras_scene(), progress=False)
    assert_results_equal(r, hdf5.read_result(hdf5.write_result(r, tmp_path / "a")))
    # an unstable run: NaNs, complete=False and its message survive
    scene = stalkdem.Scene()
    scene.simulation.duration = 0.02
    scene.simulation.dt = 1e-4        # ~13 times the stability bound
    if hasattr(scene.simulation, "allow_unstable"):
        scene.simulation.allow_unstable = True
    with pytest.raises(stalkdem.InstabilityError) as exc:
        stalkdem.simulate(scene, progress=False)
    bad = exc.value.result
    assert not bad.complete and bad.message
    back = hdf5.read_result(hdf5.write_result(bad, tmp_path / "b"))
    assert_results_equal(bad, back)
    assert not back.complete and back.message == bad.message


def test_units_columns_and_metadata(tmp_path):
    r = default_run()
    with h5py.File(hdf5.write_result(r, tmp_path), "r") as h5:
        a = h5.attrs
        assert a["format"] == "stalkdem-result"
        assert a["stalkdem_version"] == r.version == stalkdem.__version__
        assert a["dt"] == r.dt and a["complete"]
        seen = []
        h5.visititems(lambda name, obj: seen.append((name, obj))
                      if isinstance(obj, h5py.Dataset) else None)
        assert len(seen) > 30
        for name, ds in seen:
            assert "unit" in ds.attrs, name
        assert h5["series/time"].attrs["unit"] == "s"
        assert h5["frames/v"].attrs["unit"] == "m/s"
        assert h5["model/k_b"].attrs["unit"] == "N*m/rad"
        cols = list(h5["series/contact"].attrs["columns"])
        assert cols[L.CT_FZ] == "FZ" and list(h5["series/contact"].attrs[
            "column_units"])[L.CT_FZ] == "N"
        assert list(h5["series/acc"].attrs["columns"])[L.A_KINETIC] == "KINETIC"


def test_failed_write_leaves_previous_file_and_no_debris(tmp_path, monkeypatch):
    r = default_run()
    out = tmp_path / "out"
    first = hdf5.write_result(r, out)
    before = first.read_bytes()

    def boom(h5, result):
        h5.create_dataset("half", data=np.zeros(10))
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(hdf5, "_write", boom)
    with pytest.raises(RuntimeError, match="disk on fire"):
        hdf5.write_result(r, out)
    assert first.read_bytes() == before
    assert sorted(p.name for p in out.iterdir()) == ["result.h5"]


def test_unwritable_path_is_an_export_error_naming_it(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    with pytest.raises(ExportError, match="a_file"):
        hdf5.write_result(default_run(), blocker / "sub")
    with pytest.raises(ExportError, match="not_there"):
        hdf5.read_result(tmp_path / "not_there.h5")
    blocker_h5 = tmp_path / "x.h5"
    blocker_h5.write_bytes(b"\x89HDF\r\n\x1a\n" + b"\0" * 64)
    with pytest.raises(ExportError):
        hdf5.read_result(blocker_h5)


@functools.lru_cache(maxsize=None)
def _resume_run(joint_model):
    if joint_model == "spring":
        return default_run(0.03)
    scene = stalkdem.Scene()
    scene.simulation.duration = 0.03
    scene.stalk.joint_model = joint_model
    return stalkdem.simulate(scene, progress=False)


@pytest.mark.parametrize("joint_model", ["spring", "rigid"])
def test_resume_from_saved_frames_through_the_file_is_bit_identical(tmp_path,
                                                                     joint_model):
    """A frame read back from result.h5 is the whole kernel state: the run resumed from
    it ends in exactly the uninterrupted run's state (every State field bit for bit),
    from a frame with a blade in contact and from two without."""
    r = _resume_run(joint_model)
    path = hdf5.write_result(r, tmp_path)
    nf = r.frames.count
    touching = [k for k in range(1, nf - 1)
                if np.any(r.frames.table[k, :, L.CT_ELEMENT] >= 0)]
    others = [k for k in range(1, nf - 1) if k not in touching]
    assert touching, "the test wants at least one frame with a blade in contact"
    for k in (touching[0], others[0], others[len(others) // 2]):
        scene, model, state = hdf5.load_state(path, frame=k)
        assert state.time == r.frames.time[k]
        resumed = stalkdem.simulate(scene, state=state, model=model, progress=False)
        for name in r.final._fields:
            assert np.array_equal(getattr(resumed.final, name),
                                  getattr(r.final, name)), (k, name)
        assert np.array_equal(resumed.cuts, r.cuts), k
        assert resumed.steps == r.steps, k


def test_load_state_last_frame_and_bad_frame(tmp_path):
    r = default_run(0.03)
    path = hdf5.write_result(r, tmp_path)
    scene, model, state = hdf5.load_state(path)          # frame -1: the end
    assert state.time == r.final.time
    for name in "ctvw":
        assert np.array_equal(getattr(state, name), getattr(r.final, name))
    assert np.array_equal(state.G, r.final.G)
    with pytest.raises(ExportError, match="out of range"):
        hdf5.load_state(path, frame=r.frames.count)


def test_writers_registry_all_or_nothing(tmp_path, monkeypatch):
    """The stalkdem.writers entry points (the one registry), in the order stalkdem run
    runs them (hdf5 first, then by name), called as the command line calls them:
    writer(result, outdir) -> Path; each leaves its output complete or not at all, and
    no temporary files behind."""
    import exporters
    from exporters import liggghts
    from stalkdem.cli import writers
    names = list(writers())
    assert {"hdf5", "liggghts", "vtk", "yade"} <= set(names)
    assert names[0] == "hdf5" and names[1:] == sorted(names[1:])
    assert not hasattr(exporters, "WRITERS")
    registry = {name: ep.load() for name, ep in writers().items()}
    r = default_run()
    out = tmp_path / "out"
    made = {name: w(r, out) for name, w in registry.items()}
    assert made["hdf5"] == (out / "result.h5").absolute()
    for name in ("liggghts", "yade", "vtk", "lammps"):
        assert made[name] == (out / name).absolute() and made[name].is_dir()
    written = sorted(p.name for p in out.iterdir())
    assert written == sorted(p.name for p in made.values())
    # a writer failing half-way: the previous folder stays, nothing half-written
    before = sorted(p.name for p in made["liggghts"].iterdir())

    def boom(*a, **k):
        raise OSError(5, "Input/output error", "in.stalkdem")

    monkeypatch.setattr(liggghts, "_write_script", boom)
    with pytest.raises(ExportError, match="in.stalkdem"):
        registry["liggghts"](r, out)
    assert sorted(p.name for p in made["liggghts"].iterdir()) == before
    assert sorted(p.name for p in out.iterdir()) == written


def _stored_ranges(path):
    """(first byte, size, dataset) of the stored data of every dataset (every chunk of a
    chunked one)."""
    rows = []

    def visit(name, obj):
        if not isinstance(obj, h5py.Dataset):
            return
        if obj.chunks:
            for i in range(obj.id.get_num_chunks()):
                info = obj.id.get_chunk_info(i)
                rows.append((info.byte_offset, info.size, "/" + name))
        elif obj.id.get_offset() is not None:
            rows.append((obj.id.get_offset(), obj.id.get_storage_size(), "/" + name))
    with h5py.File(path, "r") as h5:
        h5.visititems(visit)
    return rows


DAMAGE_BYTES = 64
DAMAGE_COPIES = 150


def test_damaged_file_is_refused_naming_the_dataset(tmp_path):
    """64 random bytes written into copies of result.h5 at spread offsets, and a
    single flipped byte inside every dataset's stored data: every copy that differs in
    bytes the reader reads is refused, naming the dataset (or attribute) damaged; none
    loads with a wrong number. (Damage inside the file's unused, zero-filled space
    changes nothing that is read: such a copy loads bit for bit.)"""
    r = default_run(0.01)
    path = hdf5.write_result(r, tmp_path / "run")
    data = path.read_bytes()
    ranges = _stored_ranges(path)
    rng = np.random.default_rng(11)
    copy = tmp_path / "damaged.h5"
    refused = loaded = 0
    offsets = np.linspace(0, len(data) - DAMAGE_BYTES, DAMAGE_COPIES).astype(int)
    for off in offsets:
        damaged = bytearray(data)
        damaged[off:off + DAMAGE_BYTES] = rng.integers(0, 256, DAMAGE_BYTES,
                                                       dtype=np.uint8).tobytes()
        copy.write_bytes(damaged)
        hit = [name for start, size, name in ranges
               if start < off + DAMAGE_BYTES and off < start + size]
        try:
            back = hdf5.read_result(copy)
        except ExportError as exc:
            refused += 1
            msg = str(exc)
            assert msg.count(str(copy)) == 1, msg
            # (a group named: the damage hit the group's index of its members, which
            # is metadata, not a dataset's stored data, so no range above says so; with
            # the passive law's run one window covers /frames's index and /frames/v's
            # first bytes, and every member of /frames is then unreachable)
            assert ("dataset /" in msg or "group /" in msg or "attribute" in msg
                    or "HDF5" in msg), msg
            if hit and "dataset /" in msg:
                assert any(f"dataset {h} " in msg for h in hit), (hit, msg)
            continue
        loaded += 1
        assert not hit, f"damage at {off} in {hit} loaded"
        assert data[off:off + DAMAGE_BYTES] == bytes(DAMAGE_BYTES), off   # unused space
        assert_results_equal(r, back)
    assert refused >= 0.95 * DAMAGE_COPIES, (refused, loaded)
    # one flipped byte in the middle of every dataset's stored data
    for start, size, name in ranges:
        if size == 0:
            continue
        damaged = bytearray(data)
        damaged[start + size // 2] ^= 0x55
        copy.write_bytes(damaged)
        with pytest.raises(ExportError, match=f"dataset {name} is damaged"):
            hdf5.read_result(copy)


def test_export_of_a_damaged_file_exits_2_naming_it_once(tmp_path):
    import subprocess
    import sys
    path = hdf5.write_result(default_run(0.01), tmp_path / "run")
    data = bytearray(path.read_bytes())
    start, size, name = max(_stored_ranges(path), key=lambda row: row[1])
    data[start + size // 2] ^= 0xFF
    path.write_bytes(data)
    p = subprocess.run([sys.executable, "-m", "stalkdem", "export", str(path), "--to",
                        "yade", "-o", str(tmp_path / "y")], capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 2, p.stderr
    assert f"dataset {name} is damaged" in p.stderr and p.stderr.count(str(path)) == 1
    assert "Traceback" not in p.stderr and not (tmp_path / "y").exists()


def test_older_files_without_checksums_still_read(tmp_path):
    """A file of format version 1 (no digests) is read as before; a version 2 file
    whose digests were stripped is refused."""
    r = default_run(0.01)
    path = hdf5.write_result(r, tmp_path)
    with h5py.File(path, "r+") as h5:
        h5.visititems(lambda name, obj: obj.attrs.__delitem__("sha256")
                      if isinstance(obj, h5py.Dataset) else None)
        del h5.attrs["attrs_sha256"]
    with pytest.raises(ExportError, match="damaged"):
        hdf5.read_result(path)
    with h5py.File(path, "r+") as h5:
        h5.attrs["format_version"] = 1
    assert_results_equal(r, hdf5.read_result(path))
