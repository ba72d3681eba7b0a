"""Shared pytest fixtures.

``fmu_dir`` builds every FMU registered in :data:`scenarios.packaging.build.FMU_SCRIPTS` once
per test session into a temporary folder, so tests never depend on a stale ``build/fmu`` of the
work tree.
"""
from __future__ import annotations

import signal
import threading
from pathlib import Path

import pytest


@pytest.fixture
def ctrl_c():
    """A function that presses Ctrl-C on this test process, with Python's handler in place.

    Python's own handler is installed for the test (and the previous one put back after): a
    process started in the background by a non-interactive shell (``cmd &``, some CI runners)
    inherits SIGINT *ignored*, and Python then leaves it ignored, so a self-sent Ctrl-C would
    do nothing. The signal goes to the main thread (``pthread_kill``), as a terminal's reaches
    the foreground process, and not to whichever of Dask's or tqdm's threads the kernel picks
    for a process-directed ``kill``.
    """
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    main = threading.main_thread().ident
    yield lambda: signal.pthread_kill(main, signal.SIGINT)
    signal.signal(signal.SIGINT, previous)


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory) -> Path:
    """Folder holding freshly built ``<model identifier>.fmu`` files (WAcrobotPlant.fmu, ...)."""
    from scenarios.packaging.build import build_fmus

    out = tmp_path_factory.mktemp("fmu")
    built = build_fmus(out)
    missing = [name for name, path in built.items() if not Path(path).is_file()]
    if missing:
        raise RuntimeError(f"FMU build produced no file for {missing} in {out}")
    return out


@pytest.fixture(scope="session")
def plant_fmu(fmu_dir) -> Path:
    """Path of the freshly built WAcrobotPlant.fmu."""
    return fmu_dir / "WAcrobotPlant.fmu"


@pytest.fixture(scope="session")
def plant_unzip_dir(plant_fmu, tmp_path_factory) -> Path:
    """WAcrobotPlant.fmu extracted once: many instances, one folder."""
    from fmpy import extract
    return Path(extract(str(plant_fmu), unzipdir=str(tmp_path_factory.mktemp("plant_unzipped"))))


@pytest.fixture
def open_plant(plant_fmu, plant_unzip_dir):
    """Factory ``open_plant(initial, parameters=None, log=None)``: an initialised
    :class:`scenarios.verification.plants.FmuPlant` with logging on; all are closed after the
    test."""
    from scenarios.engine.fmu_log import FmuLog
    from scenarios.verification.plants import FmuPlant

    opened = []

    def factory(initial, parameters=None, log=None):
        fmu = FmuPlant(plant_fmu, parameters, initial, log=log or FmuLog(),
                       unzip_dir=plant_unzip_dir)
        opened.append(fmu)
        return fmu

    yield factory
    for fmu in opened:
        fmu.close()


@pytest.fixture(scope="session")
def native_fmu_dir(tmp_path_factory, request) -> Path:
    """Folder holding the freshly built native FMUs (compiled once; binaries cached by source
    hash in pytest's cache folder). A model whose C sources do not exist yet is absent."""
    from scenarios.packaging.native import build_native_fmus

    out = tmp_path_factory.mktemp("fmu_native")
    cache = getattr(request.config, "cache", None)   # None with -p no:cacheprovider
    build_native_fmus(out, cache_dir=cache.mkdir("wacrobot-native") if cache else None)
    return out


@pytest.fixture(scope="session")
def native_fmi3_fmu_dir(tmp_path_factory, request) -> Path:
    """Folder holding the three native FMUs built as FMI 3.0 FMUs (same model sources, the
    FMI 3.0 shim; compiled once, binaries cached like ``native_fmu_dir``'s)."""
    from scenarios.packaging.native import build_native_fmus

    out = tmp_path_factory.mktemp("fmu_native_fmi3")
    cache = getattr(request.config, "cache", None)
    build_native_fmus(out, cache_dir=cache.mkdir("wacrobot-native") if cache else None,
                      fmi_version=3)
    return out


#: The coupling schemes every scenario runs with in ``fmu_runs``.
COUPLINGS = ("gauss-seidel", "jacobi")


@pytest.fixture(scope="session")
def fmu_paths(fmu_dir):
    """{model identifier: path} of the plant and controller FMUs a scenario run needs."""
    from scenarios.runner import CONTROLLER, PLANT

    paths = {PLANT: fmu_dir / f"{PLANT}.fmu", CONTROLLER: fmu_dir / f"{CONTROLLER}.fmu"}
    missing = [str(p) for p in paths.values() if not p.is_file()]
    if missing:
        pytest.fail(f"FMUs not built: {missing}")
    return paths


@pytest.fixture(scope="session")
def fmu_runs(fmu_paths):
    """(scenario name, coupling) -> (Scenario, RunResult) of the paper's scenarios in their
    default (quasi-static) mode, each run once per session (shared by several test modules)."""
    from scenarios.runner import run_scenario_fmu
    from scenarios.spec import PAPER_SCENARIOS, load_scenario

    runs = {}
    for name in PAPER_SCENARIOS:
        scenario = load_scenario(name)
        for coupling in COUPLINGS:
            runs[name, coupling] = (scenario, run_scenario_fmu(scenario, fmu_paths,
                                                               coupling=coupling))
    return runs


class Wine:
    """Runs Windows programs under ``wine64`` in one prefix (see the ``wine`` fixture)."""

    def __init__(self, loader: str, server: str, prefix: Path):
        import os
        self.loader, self.server, self.prefix = loader, server, prefix
        # No debug channels; no Mono/Gecko installer when the prefix is created; no display.
        self.env = {**os.environ, "WINEPREFIX": str(prefix), "WINEDEBUG": "-all",
                    "WINEDLLOVERRIDES": "mscoree,mshtml=d"}
        self.env.pop("DISPLAY", None)

    def run(self, exe, *args, timeout=120, cwd=None):
        """``exe args`` under Wine: a CompletedProcess with text stdout/stderr."""
        import subprocess
        return subprocess.run([self.loader, str(exe), *map(str, args)], capture_output=True,
                              text=True, env=self.env, timeout=timeout, cwd=cwd)


def _wine_programs():
    """(wine64 loader, wineserver) on this machine, or None: ``$WINE`` if set, else wine64
    on PATH or where Debian's wine64 package puts it, /usr/lib/wine (the ``wine`` on PATH is a
    wrapper that looks for wine32 first)."""
    import os
    import shutil
    candidates = ((os.environ["WINE"],) if os.environ.get("WINE") else
                  (shutil.which("wine64"), "/usr/lib/wine/wine64", shutil.which("wine")))
    for loader in candidates:
        if loader and os.access(loader, os.X_OK):
            folder = Path(loader).parent
            server = next((str(p) for p in (folder / "wineserver64", folder / "wineserver")
                           if p.is_file()), shutil.which("wineserver"))
            if server:
                return loader, server
    return None


@pytest.fixture(scope="session")
def wine(request, tmp_path_factory):
    """A :class:`Wine` whose prefix is ready and whose wineserver runs for the whole session.

    The prefix (~700 MB, ~10 s to create) lives in pytest's cache folder, so it is made once
    per machine and clone (a temporary folder with ``-p no:cacheprovider``). The session
    starts one persistent wineserver and Wine's services with output to /dev/null: a service
    started by a captured run would hold that run's pipes open after it ends. The server is
    stopped at the end of the session. Skipped, naming the package, without Wine.
    """
    import subprocess
    programs = _wine_programs()
    if programs is None:
        pytest.skip("Wine is not installed: install wine64 (Debian/Ubuntu: apt-get install "
                    "wine64) to run the Windows binaries")
    cache = getattr(request.config, "cache", None)
    prefix = cache.mkdir("wacrobot-wine-prefix") if cache else tmp_path_factory.mktemp("wine")
    runner = Wine(*programs, prefix)
    quiet = dict(stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                 stderr=subprocess.DEVNULL, env=runner.env)
    subprocess.run([runner.server, "-p"], timeout=60, **quiet)   # fails if one runs: fine
    boot = subprocess.run([runner.loader, "wineboot", "--init"], timeout=600, **quiet)
    if boot.returncode != 0:
        pytest.fail(f"wineboot in {prefix} failed (exit {boot.returncode})")
    yield runner
    subprocess.run([runner.server, "-k"], timeout=60, **quiet)


@pytest.fixture(scope="module")
def cluster():
    """A one-worker local cluster of the sweep driver and its client, one per test module
    (the lost-worker tests kill its worker: no other module sees that)."""
    from distributed import Client

    from scenarios.sweep.driver import local_cluster

    cluster = local_cluster(1)
    client = Client(cluster)
    yield cluster, client
    client.close()
    cluster.close()
