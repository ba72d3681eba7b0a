"""The whole 12 s `wheels` loop of the C host under valgrind memcheck (not part of CI: ~30 s).

    python tests/c_host/run_valgrind.py [--fmu-dir build/fmu-native]

Builds the host and (if needed) the native FMUs, writes the host configuration with the
function the CI test uses, runs ``valgrind --error-exitcode=9 --leak-check=full`` and exits with
valgrind's status (0: no invalid read/write, no definite leak).
"""
from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[1]))
sys.path.insert(0, str(HERE.parent))

from test_native_c_host import HOST_SOURCE, write_config  # noqa: E402

from scenarios.packaging.native import find_compiler, fmi_header_dir, native_fmu_folder  # noqa: E402
from scenarios.spec import load_scenario  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fmu-dir", default=None, help="native FMUs (default: build/fmu-native)")
    parser.add_argument("--scenario", default="wheels")
    args = parser.parse_args()
    valgrind = shutil.which("valgrind")
    if valgrind is None:
        print("error: valgrind is not installed (apt-get install valgrind)", file=sys.stderr)
        return 2
    fmu_dir = native_fmu_folder(args.fmu_dir, quiet=False)
    with tempfile.TemporaryDirectory(prefix="wacrobot_valgrind_") as tmp:
        tmp = Path(tmp)
        exe = tmp / "wacrobot_host"
        subprocess.run([find_compiler(), "-std=c99", "-O2", "-g", f"-I{fmi_header_dir()}",
                        str(HOST_SOURCE), "-o", str(exe), "-ldl"], check=True)
        config = tmp / "host.cfg"
        write_config(config, fmu_dir, load_scenario(args.scenario), tmp)
        proc = subprocess.run([valgrind, "--error-exitcode=9", "--leak-check=full",
                               "--errors-for-leak-kinds=definite", str(exe), str(config)])
    return proc.returncode


if __name__ == "__main__":
    sys.exit(main())
