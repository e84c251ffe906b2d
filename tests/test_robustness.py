"""Every scene file is answered cleanly: a fuzzed corpus built from the default scene.

Every key of the default scene x (wrong types, negative, zero, NaN, inf, tiny, huge, the
range's top, the other choices), and whole-file cases (empty, binary, not UTF-8, invalid
TOML, a key or a table given twice, ``[[cut]]``, an unknown section or key, a 1e6
character value), each run with ``stalkdem run SCENE -o OUT --no-export`` over an OUT
that holds an earlier run. Every case must end with

* exit 0, OUT wholly the new run and every summary figure finite, or
* exit 2 (bad input) with a one-paragraph message naming the key (or the file), or
  exit 3 (unstable) with one saying when and where, and no traceback;

OUT holds the earlier run unless the run completed (0, or 3: what was recorded), and
nothing is left beside it. The corpus runs in this process through
``stalkdem.cli.main`` (a case that would run is shortened to CORPUS_DURATION); a few
cases run as real subprocesses too. Each case runs under a hang guard (an alarm that
fails it after HANG_GUARD_S): it catches hangs, it does not time anything.
"""
from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import math
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from stalkdem import Scene
from stalkdem.cli import main
from stalkdem.scene import SECTIONS, to_toml

#: simulated time of a corpus case that runs: past the first blade contact (0.25 ms)
CORPUS_DURATION = "3e-4"
#: a case still going after this long is a hang (s); the slowest case takes ~5 s here
HANG_GUARD_S = 120
EARLIER = {"earlier": "run"}


def _with_value(text: str, section: str, key: str, raw: str) -> str:
    """The scene text with ``key`` of ``[section]`` set to the TOML text ``raw``."""
    out, current = [], None
    for line in text.splitlines():
        if line.startswith("["):
            current = line.strip("[]")
        if current == section and line.startswith(f"{key} = "):
            line = f"{key} = {raw}"
        out.append(line)
    return "\n".join(out) + "\n"


def _variants(f: dataclasses.Field, default) -> dict:
    """TOML texts of bad and extreme values for one scene field."""
    md = f.metadata
    if md["kind"] == "auto_or_float" or f.type in ("float", float):
        v = {"string": '"x"', "array": "[1.0]", "table": "{ a = 1 }",
             "datetime": "1979-05-27T07:32:00Z", "bool": "true", "negative": "-1.0",
             "zero": "0.0", "nan": "nan", "inf": "inf", "-inf": "-inf",
             "tiny": "1e-300", "huge": "1e300"}
        if md["hi"] is not None:
            v["top"] = repr(float(md["hi"]))
        return v
    if f.type in ("int", int):
        return {"float": "2.5", "string": '"3"', "bool": "false", "negative": "-1",
                "zero": "0", "tiny": "1", "huge": "9223372036854775807",
                "top": str(md["hi"])}
    if f.type in ("bool", bool):
        return {"int": "1", "string": '"true"', "float": "0.0",
                "other": "false" if default else "true"}
    return {"int": "3", "unknown": '"nope"', "empty": '""',
            **{f"choice-{c}": f'"{c}"' for c in md["choices"]}}


def _corpus():
    template = to_toml(Scene())
    short = _with_value(template, "simulation", "duration", CORPUS_DURATION)
    cases = []
    for section, cls in SECTIONS.items():
        default = cls()
        for f in dataclasses.fields(cls):
            base = template if (section, f.name) == ("simulation", "duration") else short
            for what, raw in _variants(f, getattr(default, f.name)).items():
                cases.append((f"{section}.{f.name}={what}",
                              _with_value(base, section, f.name, raw).encode(),
                              f"{section}.{f.name}"))
    body = short.encode()
    cases += [
        ("file=empty", b"", None),
        ("file=binary", bytes(range(256)) * 8, "scene.toml"),
        ("file=not-utf8", b"# r\xe9glage de la coupe\n" + body, "scene.toml"),
        ("file=utf8-bom", b"\xef\xbb\xbf" + body, None),
        ("file=invalid-toml", b"[stalk\nelements = 3\n", "scene.toml"),
        ("file=invalid-value", b"[stalk]\nelements = = 3\n", "stalk.elements"),
        ("file=duplicate-key", body + b"[stalk]\n", "stalk"),
        ("file=duplicate-key-in-table",
         body.replace(b"elements = 15\n", b"elements = 15\nelements = 16\n"),
         "stalk.elements"),
        ("file=array-of-tables", body + b"\n[[cut]]\nforce = 3.0\n", "cut"),
        ("file=only-array-of-tables", b"[[cut]]\nforce = 3.0\n", "cut"),
        ("file=unknown-section", body + b"\n[blades]\nn = 3\n", "blades"),
        ("file=unknown-key", body.replace(b"[stalk]\n", b"[stalk]\nlenght = 0.5\n"),
         "stalk.lenght"),
        ("file=top-level-key", b"elements = 3\n", "elements"),
        ("file=long-value", b'[rotor]\nrotation = "' + b"x" * 1_000_000 + b'"\n',
         "rotor.rotation"),
        ("file=dotted-keys", b"stalk.elements = 4\nsimulation.duration = "
         + CORPUS_DURATION.encode() + b"\n", None),
    ]
    return cases


CORPUS = _corpus()


class _Hang(Exception):
    pass


@contextlib.contextmanager
def _hang_guard(seconds):
    def alarm(signum, frame):
        raise _Hang(f"still going after {seconds} s: a hang")
    old = signal.signal(signal.SIGALRM, alarm)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def run_cli(*argv):
    """(exit status, stdout, stderr) of ``stalkdem ARGV`` in this process."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main([str(a) for a in argv])
        except SystemExit as exc:       # argparse: --help, --version, bad flags
            code = exc.code
    return code, out.getvalue(), err.getvalue()


def _earlier_run(out: Path) -> dict:
    out.mkdir()
    (out / "summary.json").write_text(json.dumps(EARLIER))
    (out / "contact_force.png").write_bytes(b"earlier plot")
    return {p.name: p.read_bytes() for p in out.iterdir()}


def _finite_figures(obj, where="summary"):
    """Every number in a summary is finite (None is allowed: no cut, no energy/cut)."""
    if isinstance(obj, dict):
        for k, v in obj.items():
            _finite_figures(v, f"{where}.{k}")
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            _finite_figures(v, f"{where}[{i}]")
    elif isinstance(obj, float):
        assert math.isfinite(obj), f"{where} = {obj}"


def check_outcome(code, stdout, stderr, out: Path, before: dict, key, name):
    """The corpus contract for one case (see the module docstring)."""
    assert "Traceback" not in stderr + stdout, (name, stderr)
    assert code in (0, 2, 3), (name, code, stderr)
    leftovers = [p.name for p in out.parent.iterdir() if p.name.startswith(".")]
    assert not leftovers, (name, leftovers)
    if code == 2:
        message = stderr.strip()
        assert message.startswith("stalkdem: error: "), (name, stderr)
        assert "\n\n" not in message and len(message) < 2000, (name, message)
        if key is not None:
            assert key in message, (name, key, message)
        assert {p.name: p.read_bytes() for p in out.iterdir()} == before, name
        return
    summary = json.loads((out / "summary.json").read_text())
    assert summary != EARLIER and (out / "contact_force.png").stat().st_size > 1000
    assert sorted(p.name for p in out.iterdir()) == ["contact_force.png",
                                                     "summary.json"], name
    if code == 0:
        assert summary["complete"] is True, name
        _finite_figures(summary)
        # nothing on stderr but, for the range's extremes, the balance warnings
        # (a coarse contact step on a 0.1 m stalk, 64 blades, the seed law)
        assert all(line.startswith("stalkdem: warning: the energy balance on the ")
                   for line in stderr.splitlines()), (name, stderr)
    else:
        assert summary["complete"] is False and summary["message"], name
        message = stderr.strip()
        assert message.startswith("stalkdem: error: ") and "at t =" in message \
            and "element" in message, (name, message)


@pytest.mark.parametrize("name, text, key", CORPUS, ids=[c[0] for c in CORPUS])
def test_corpus_case_is_answered_cleanly(tmp_path, name, text, key):
    scene = tmp_path / "scene.toml"
    scene.write_bytes(text)
    out = tmp_path / "out"
    before = _earlier_run(out)
    with _hang_guard(HANG_GUARD_S):
        code, stdout, stderr = run_cli("run", scene, "-o", out, "--no-export", "-q")
    check_outcome(code, stdout, stderr, out, before, key, name)


def test_corpus_covers_every_key_and_kind():
    """The corpus holds every section key with every kind of bad value."""
    names = {c[0] for c in CORPUS}
    for section, cls in SECTIONS.items():
        for f in dataclasses.fields(cls):
            kinds = {n.split("=", 1)[1] for n in names
                     if n.startswith(f"{section}.{f.name}=")}
            if f.type in ("float", float) or f.metadata["kind"]:
                assert {"string", "negative", "zero", "nan", "inf", "tiny",
                        "huge"} <= kinds, f.name
            elif f.type in ("int", int):
                assert {"float", "negative", "zero", "huge"} <= kinds, f.name
            else:
                assert len(kinds) >= 3, f.name
    assert len(CORPUS) > 300


SUBPROCESS_CASES = ["stalk.length=nan", "simulation.dt=tiny", "stalk.elements=top",
                    "file=binary", "file=invalid-toml", "rotor.enabled=other"]


def stalkdem(*args, **kw):
    return subprocess.run([sys.executable, "-m", "stalkdem", *map(str, args)],
                          capture_output=True, text=True, timeout=HANG_GUARD_S, **kw)


@pytest.mark.parametrize("name", SUBPROCESS_CASES)
def test_corpus_cases_as_real_processes(tmp_path, name):
    """A few corpus cases through the real command line (a fresh process, its own
    exit status and stderr)."""
    _, text, key = next(c for c in CORPUS if c[0] == name)
    scene = tmp_path / "scene.toml"
    scene.write_bytes(text)
    out = tmp_path / "out"
    before = _earlier_run(out)
    p = stalkdem("run", scene, "-o", out, "--no-export", "-q")
    check_outcome(p.returncode, p.stdout, p.stderr, out, before, key, name)


def test_a_step_above_the_bound_exits_2_without_a_traceback(tmp_path):
    """simulate refuses a hand-set dt above the stability bound (a SceneError raised
    once the model is built): one message, exit 2, OUT untouched."""
    scene = tmp_path / "scene.toml"
    scene.write_text("[simulation]\ndt = 1e-3\n")
    out = tmp_path / "out"
    before = _earlier_run(out)
    p = stalkdem("run", scene, "-o", out)
    assert p.returncode == 2, p.stderr
    assert p.stderr.count("\n") == 1 and "simulation.dt" in p.stderr \
        and "stability bound" in p.stderr and "Traceback" not in p.stderr
    assert {q.name: q.read_bytes() for q in out.iterdir()} == before
