"""``wacrobot manifold``: the equilibrium sets for several values of C (paper Fig. 2).

Left: the first-arm branch (eq. 14), the absolute second-arm angle that balances a first-arm
angle theta2. Right: the second-arm branch (eq. 18), the first-arm angle that balances an
absolute second-arm angle. C = (m3 l2 + m2 lc2) / (m3 lc3) (eq. 15) is varied through lc3
(the second arm's centre of mass; l3 grows with it when needed), all other parameters from
Table 2, and every curve comes from ``plant``'s manifold functions over their feasible range.
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

from plant import (
    WAcrobotParameters,
    equilibrium_first_arm,
    equilibrium_second_arm,
    first_arm_limit,
    parameter_C,
    second_arm_limit,
)

__all__ = ["params_with_C", "manifold_figure", "check_c_values", "DEFAULT_C_VALUES", "C_MIN",
           "C_MAX", "MAX_C_VALUES"]

DEFAULT_C_VALUES = (0.25, 0.5, 0.75, 1.0, 1.25, 2.0)
DEFAULT_OUT = Path("results") / "manifold.png"
#: The narrowest feasible range of a branch the figure draws [rad]: C > 1 limits the first arm
#: to |theta2| <= arcsin(1/C), C < 1 the second arm to |theta3_abs| <= arcsin(C) (the existence
#: condition, plant/equilibrium.py); a range under 1 degree is a vertical line on axes of +-90
#: degrees.
MIN_BRANCH_RANGE = math.radians(1.0)
#: The range of C the figure draws: sin(1 deg) = 0.01745 to 1/sin(1 deg) = 57.30. With Table 2's
#: other parameters the second arm's centre of mass is then lc3 = 0.179 m / C: 10.3 m to 3.1 mm.
C_MIN = math.sin(MIN_BRANCH_RANGE)
C_MAX = 1.0 / C_MIN
#: Most values of C in one figure: the colours of matplotlib's default cycle (Table 2's curve is
#: black); more repeat a colour, and two curves of one colour cannot be told apart.
MAX_C_VALUES = 10


def _shown_range() -> str:
    """[C_MIN, C_MAX] in four digits, rounded inwards (every value shown is accepted)."""
    from .limits import shown_bound

    return f"{shown_bound(C_MIN, up=True, digits=4):g} to {shown_bound(C_MAX, digits=4):g}"


def check_c_values(values) -> list:
    """The distinct values of ``values`` (``--C``), sorted; a ValueError naming ``--C`` and its
    bounds for a value that is not finite and positive, outside [:data:`C_MIN`,
    :data:`C_MAX`], or more than :data:`MAX_C_VALUES` of them."""
    from .limits import shown_bound

    values = [float(c) for c in values]
    bad = [c for c in values if not (math.isfinite(c) and c > 0.0)]
    if bad:
        raise ValueError(f"--C values must be finite and positive, got {bad}")
    bad = [c for c in values if not C_MIN <= c <= C_MAX]
    if bad:
        a = parameter_C(WAcrobotParameters()) * WAcrobotParameters().lc3   # m3 l2 + m2 lc2 / m3
        raise ValueError(
            f"--C {' '.join(f'{c:g}' for c in bad)}: each C must be from "
            f"{_shown_range()} (sin 1 deg to "
            "1/sin 1 deg): beyond, one branch's equilibria lie within 1 degree of the upright, "
            "a vertical line in the figure, and the second arm's centre of mass would be at lc3 = "
            f"{a:.3g} m / C, over {shown_bound(a / C_MIN, digits=3):g} m or under "
            f"{shown_bound(1000 * a / C_MAX, up=True, digits=2):g} mm")
    distinct = sorted(set(values))
    if len(distinct) > MAX_C_VALUES:
        raise ValueError(f"--C: {len(distinct)} values are more than the {MAX_C_VALUES} one "
                         f"figure tells apart (its colours); give at most {MAX_C_VALUES}")
    return distinct


def params_with_C(c: float, base: WAcrobotParameters | None = None) -> WAcrobotParameters:
    """Table 2 (or ``base``) with lc3 chosen so that the parameter C equals ``c``."""
    p = WAcrobotParameters() if base is None else base
    if not c > 0.0:
        raise ValueError(f"C = {c} must be positive")
    lc3 = (p.m3 * p.l2 + p.m2 * p.lc2) / (p.m3 * c)
    return p.replace(lc3=lc3, l3=max(p.l3, lc3))


def manifold_figure(c_values=DEFAULT_C_VALUES, points=801):
    """The figure of the equilibrium sets for each C of ``c_values`` and Table 2's.

    Raises
    ------
    ValueError
        A value outside :func:`check_c_values`'s bounds.
    """
    from matplotlib.figure import Figure

    c_values = check_c_values(c_values)
    table2 = parameter_C(WAcrobotParameters())
    fig = Figure(figsize=(11, 4.8), dpi=110, layout="constrained")
    left, right = fig.subplots(1, 2)
    values = sorted(set(map(float, c_values)) | {round(table2, 4)})
    for c in values:
        p = params_with_C(c)
        is_table = abs(c - table2) < 1e-3
        style = dict(linewidth=2.4, color="k") if is_table else dict(linewidth=1.3)
        label = f"C = {c:g}" + (" (Table 2)" if is_table else "")
        lim1 = first_arm_limit(p)
        theta2 = np.linspace(-lim1, lim1, points)
        eq = equilibrium_first_arm(theta2, p)
        left.plot(theta2, eq.theta3_abs, label=label, **style)
        lim2 = second_arm_limit(p)
        theta3_abs = np.linspace(-lim2, lim2, points)
        eq2 = equilibrium_second_arm(theta3_abs, p)
        right.plot(theta3_abs, eq2.theta2, label=label, **style)
    left.set_xlabel("first-arm angle theta2 [rad]")
    left.set_ylabel("absolute second-arm angle theta3_abs [rad]")
    left.set_title("first-arm branch (eq. 14): theta3_abs = arcsin(-C sin theta2)", fontsize=10)
    right.set_xlabel("absolute second-arm angle theta3_abs [rad]")
    right.set_ylabel("first-arm angle theta2 [rad]")
    right.set_title("second-arm branch (eq. 18): theta2 = arcsin(-sin(theta3_abs) / C)",
                    fontsize=10)
    for ax in (left, right):
        ax.grid(True, alpha=0.3)
        ax.axhline(0, color="0.5", linewidth=0.6)
        ax.axvline(0, color="0.5", linewidth=0.6)
        ax.legend(fontsize=8, loc="upper right")
    fig.suptitle("Equilibrium sets of the WAcrobot for several C = (m3 l2 + m2 lc2) / (m3 lc3) "
                 "(paper Fig. 2; C > 1 limits the first-arm range, C < 1 the second-arm range)",
                 fontsize=10)
    return fig


#: The mark (PNG ``Software`` text) of the figure this command writes.
MANIFOLD_COMMAND = "wacrobot manifold"


def register(subparsers):
    p = subparsers.add_parser("manifold", help="plot the equilibrium sets for several C (Fig. 2)",
                              description="Plot the equilibrium manifold for several values of "
                                          "the parameter C (paper Fig. 2).")
    p.add_argument("--out", default=str(DEFAULT_OUT),
                   help="PNG file, or a folder to write manifold.png into (default: %(default)s)")
    p.add_argument("--C", dest="c_values", type=float, nargs="+", default=list(DEFAULT_C_VALUES),
                   metavar="C", help="values of the dimensionless C = (m3 l2 + m2 lc2) / "
                                     f"(m3 lc3), each from {_shown_range()}, at most "
                                     f"{MAX_C_VALUES} (default: %(default)s; Table 2's is "
                                     "always added)")
    p.set_defaults(func=_cli_manifold)


def _cli_manifold(args) -> int:
    try:
        check_c_values(args.c_values)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    if out.is_dir() or not out.suffix:
        # `--out results` means the folder, as for `wacrobot run --out`.
        out = out / DEFAULT_OUT.name
    if out.suffix.lower() != ".png":
        print(f"error: --out {args.out}: the figure is a PNG file (or give a folder)",
              file=sys.stderr)
        return 2
    from .run_output import OutputError, StagedFiles, check_output_file

    try:       # only an earlier figure of this command is replaced (the single-file rule)
        check_output_file(out, MANIFOLD_COMMAND)
    except OutputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        figure = manifold_figure(args.c_values)
    except ValueError as exc:   # a C no valid parameter set has (ParameterError is one)
        print(f"error: --C {' '.join(f'{c:g}' for c in args.c_values)}: {exc}", file=sys.stderr)
        return 2
    out.parent.mkdir(parents=True, exist_ok=True)
    with StagedFiles() as staged:    # the PNG's Software text is the command's mark
        figure.savefig(staged.file(out), format="png", metadata={"Software": MANIFOLD_COMMAND})
    print(f"wrote {out}")
    return 0
