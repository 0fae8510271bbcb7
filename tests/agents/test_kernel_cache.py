"""The agents' numba cache is keyed by their sources, so an edit to a called kernel is never masked."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numba

import pipeline
from pipeline.agents.fitted_rmax import acting
from pipeline.agents.kernel_cache import sources_digest

CALLER = """
import numba
from pathlib import Path
from pipeline.agents.kernel_cache import keyed_numba_cache
KEYED = {keyed}
if KEYED:
    with keyed_numba_cache(Path(__file__).parent):
        from kpkg import callee
        @numba.njit(cache=True)
        def caller(x):
            return callee.g(x)
else:
    from kpkg import callee
    @numba.njit(cache=True)
    def caller(x):
        return callee.g(x)
print(caller(1))
"""


def _run(pkg: Path, cache: Path) -> str:
    env = {
        **os.environ,
        "NUMBA_CACHE_DIR": str(cache),
        "PYTHONPATH": f"{pkg.parent}{os.pathsep}{Path(pipeline.__file__).parents[1]}",
    }
    out = subprocess.run(
        [sys.executable, "-c", "import kpkg.caller"], env=env, capture_output=True, text=True, check=True
    )
    return out.stdout.strip()


def _package(root: Path, keyed: bool) -> Path:
    pkg = root / "kpkg"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "callee.py").write_text("import numba\n@numba.njit(cache=True)\ndef g(x):\n    return x + 1\n")
    (pkg / "caller.py").write_text(textwrap.dedent(CALLER.format(keyed=keyed)))
    return pkg


def test_numba_alone_keeps_a_stale_callee_and_the_keyed_cache_does_not(tmp_path: Path) -> None:
    for keyed, after_edit in ((False, "2"), (True, "11")):  # numba alone still runs the old g(x) = x + 1
        pkg = _package(tmp_path / f"keyed-{keyed}", keyed)
        cache = tmp_path / f"cache-{keyed}"
        assert _run(pkg, cache) == "2"
        (pkg / "callee.py").write_text(
            "import numba\n@numba.njit(cache=True)\ndef g(x):\n    return x + 10\n"
        )
        assert _run(pkg, cache) == after_edit


def test_the_digest_follows_every_source_file(tmp_path: Path) -> None:
    (tmp_path / "a.py").write_text("x = 1\n")
    (tmp_path / "b.py").write_text("y = 1\n")
    first = sources_digest(tmp_path)
    (tmp_path / "b.py").write_text("y = 2\n")
    assert sources_digest(tmp_path) != first
    (tmp_path / "b.py").write_text("y = 1\n")
    assert sources_digest(tmp_path) == first
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "c.py").write_text("z = 1\n")
    assert sources_digest(tmp_path) != first  # a sub-package's files count too


def test_agent_kernels_cache_under_their_version_and_the_setting_is_restored() -> None:
    digest = sources_digest(Path(acting.__file__).parent.parent)  # the agents' package, sub-packages included
    path = Path(acting.q_at._cache._cache_path)  # type: ignore[attr-defined]  # numba internals: where this kernel's cache lives
    assert f"numba-{digest}" in path.parts
    assert f"numba-{digest}" not in str(numba.config.CACHE_DIR)  # type: ignore[attr-defined]
