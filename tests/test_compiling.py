"""Compiling the kernels (stalkdem.compiling): the fork that fills numba's cache on a
fresh machine compiles nothing the run does not use, and changes no result."""
import json
import os
import subprocess
import sys
import textwrap

#: run in a fresh process: the default scene, then every compiled function of stalkdem
#: with its specialisations
_PROBE = textwrap.dedent("""
    import json, sys
    import numba, stalkdem
    from stalkdem import compiling
    r = stalkdem.simulate(stalkdem.Scene(), progress=False)
    out = {}
    for name, mod in list(sys.modules.items()):
        if not name.startswith("stalkdem"):
            continue
        for attr, obj in vars(mod).items():
            if isinstance(obj, numba.core.registry.CPUDispatcher) and obj.signatures:
                out[f"{obj.py_func.__module__}.{attr}"] = [str(s) for s in obj.signatures]
    print(json.dumps({"specialisations": out, "knife_work_J": r.knife_work,
                      "steps": r.steps}))
""")


def _probe(tmp_path, cache: str, fork: bool):
    env = dict(os.environ, NUMBA_CACHE_DIR=cache)
    code = _PROBE if fork else _PROBE.replace(
        "from stalkdem import compiling", "from stalkdem import compiling\n"
        "compiling._can_fork = lambda: False")
    p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                       text=True, timeout=600, cwd=tmp_path)
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout.strip().splitlines()[-1])


def test_the_compile_fork_compiles_only_what_the_run_uses_and_changes_nothing(tmp_path):
    # a fresh cache, so that the fork compiles (a filled cache would only be loaded)
    fresh = _probe(tmp_path, str(tmp_path / "cache"), fork=True)
    extra = {k: v for k, v in fresh["specialisations"].items() if len(v) > 1}
    assert not extra, f"compiled for more than one argument type: {extra}"
    assert "stalkdem.passive_contact.passive_contact_forces" in fresh["specialisations"]
    # the same run without the fork (the cache filled by the run above, loaded)
    serial = _probe(tmp_path, str(tmp_path / "cache"), fork=False)
    assert (serial["knife_work_J"], serial["steps"]) == (fresh["knife_work_J"],
                                                         fresh["steps"])
