"""``wacrobot build``: package the slave classes into FMI 2.0 co-simulation FMUs."""
from __future__ import annotations

from pathlib import Path

from pythonfmu import FmuBuilder

import plant

__all__ = ["FMU_SCRIPTS", "DEFAULT_OUT", "build_fmus"]

HERE = Path(__file__).resolve().parent
DEFAULT_OUT = Path("build") / "fmu"

#: model identifier -> (slave script, packages bundled beside it).
FMU_SCRIPTS = {
    "WAcrobotPlant": (HERE / "wacrobot_plant_fmu.py", ("plant", "fmu_src")),
}

_OPTIONS = dict(canGetAndSetFMUstate=True, canSerializeFMUstate=True)


def _package_dir(name: str) -> Path:
    return Path(__import__(name).__file__).resolve().parent


def build_fmus(out_dir=DEFAULT_OUT, names=None) -> dict:
    """Build the FMUs into ``out_dir``; return model identifier -> path of the .fmu."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    built = {}
    for name, (script, packages) in FMU_SCRIPTS.items():
        if names is not None and name not in names:
            continue
        project_files = [_package_dir(p) for p in packages]
        path = FmuBuilder.build_FMU(script, dest=out_dir / f"{name}.fmu",
                                    project_files=project_files, **_OPTIONS)
        built[name] = Path(path)
    return built


def register(subparsers):
    p = subparsers.add_parser("build", help="build the plant and controller FMUs",
                              description="Build the FMI 2.0 co-simulation FMUs with pythonfmu.")
    p.add_argument("--out", default=str(DEFAULT_OUT), help="output folder (default: %(default)s)")
    p.set_defaults(func=_cli_build)


def _cli_build(args) -> int:
    for name, path in build_fmus(args.out).items():
        print(f"built {name}: {path}")
    return 0
