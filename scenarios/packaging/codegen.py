"""Generate the native FMUs' C equations from ``plant/`` (physics written once).

The plant's own Python functions are evaluated on sympy symbols: :class:`plant.WAcrobotModel`
is built from a namespace of symbolic parameters (its ``__init__`` is plain arithmetic), and its
equations and those of :mod:`plant.equilibrium` are called with :data:`SYMBOLIC`, the sympy
math backend (:mod:`plant.backend`). So the C code is a transcription of exactly the terms the
Python FMUs evaluate, not a second derivation; the Jacobians are sympy derivatives of those
expressions. sympy's C99 printer writes them, after common-subexpression
elimination, into ``fmu_src/native/generated/wacrobot_equations.{c,h}`` (committed; a test
regenerates them and fails on any difference, another compares them with ``plant`` at random
states).

Run ``python -m scenarios.packaging.codegen`` after changing ``plant/`` (``--check`` only
compares).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from types import SimpleNamespace

import sympy as sp
from sympy.printing.c import C99CodePrinter
from sympy.printing.precedence import PRECEDENCE

import plant.equilibrium
import plant.integrate
from plant import PARAMETER_NAMES, PARAMETERS, STATE_NAMES, WAcrobotModel
from plant.backend import MathBackend
from plant.integrate import MAX_SUBSTEP_RULE
from plant.params import AT_MOST_MESSAGE, BOUND_MESSAGE, NOT_FINITE_MESSAGE

__all__ = ["OUT_DIR", "generate", "write", "main"]

OUT_DIR = Path(__file__).resolve().parents[2] / "fmu_src" / "native" / "generated"
HEADER_NAME = "wacrobot_equations.h"
SOURCE_NAME = "wacrobot_equations.c"
CONTROLLER_HEADER_NAME = "wacrobot_controller_parameters.h"

_P = tuple(sp.Symbol(f"p_{name}", real=True) for name in PARAMETER_NAMES)
_X = tuple(sp.Symbol(name, real=True) for name in STATE_NAMES)
_U = (sp.Symbol("tau1", real=True), sp.Symbol("tau2", real=True))
_ARG = sp.Symbol("arg", real=True)
#: Printed as a call of the static helper of the same name (clip to [-1, 1], as np.clip does).
_CLIP = sp.Function("wac_clip")

#: sympy's functions for the plant's equations (``clip`` as the C helper ``wac_clip``).
SYMBOLIC = MathBackend(sin=sp.sin, cos=sp.cos, arcsin=sp.asin, sqrt=sp.sqrt, maximum=sp.Max,
                       clip=lambda v, lo, hi: _CLIP(v))


def _model(wheel_reaction: bool) -> WAcrobotModel:
    params = SimpleNamespace(**dict(zip(PARAMETER_NAMES, _P)), wheel_reaction=wheel_reaction)
    return WAcrobotModel(params)


def _expressions():
    """name -> list of sympy expressions of every generated function."""
    out = {}
    for reaction in (False, True):
        model = _model(reaction)
        xdot = list(model.derivatives(*_X, *_U, m=SYMBOLIC))
        z = sp.Matrix(xdot)
        out[f"derivatives_{int(reaction)}"] = xdot
        out[f"jac_A_{int(reaction)}"] = list(z.jacobian(sp.Matrix(_X)))
        out[f"jac_B_{int(reaction)}"] = list(z.jacobian(sp.Matrix(_U)))
    model = _model(False)
    gravity = [sp.sympify(g) for g in model.gravity(_X[1], _X[2], SYMBOLIC)]
    out["gravity"] = gravity
    out["gravity_jacobian"] = list(sp.Matrix(gravity).jacobian(sp.Matrix(_X[:3])))
    out["energy"] = [model.energy(*_X, m=SYMBOLIC)]
    out["energy_gradient"] = [sp.diff(out["energy"][0], v) for v in _X]
    pns = model.params
    out["parameter_C"] = [plant.equilibrium.parameter_C(pns)]
    for branch in ("first_arm", "second_arm"):
        # The feasibility ratio (|ratio| <= 1 + 1e-15) and the equilibrium, as plant has them.
        ratio, theta2, theta3_abs, tau2 = plant.equilibrium.manifold_point(
            branch, _ARG, pns, SYMBOLIC)
        out[f"{branch}_ratio"] = [ratio]
        # The fields of plant.Equilibrium (tau1 is 0 on the manifold).
        out[branch] = [theta2, theta3_abs - theta2, theta3_abs, sp.Integer(0), tau2]
    out["first_arm_slope"] = [plant.equilibrium.first_arm_slope(_ARG, pns, SYMBOLIC)]
    out["second_arm_slope"] = [plant.equilibrium.second_arm_slope(_ARG, pns, SYMBOLIC)]
    return out


class _Printer(C99CodePrinter):
    """C99 printer; small integer powers as products (like plant's w*w, no pow() call)."""

    def _print_Pow(self, expr):
        base, exp = expr.as_base_exp()
        if exp.is_Integer and 2 <= int(exp) <= 4:
            b = self.parenthesize(base, PRECEDENCE["Mul"])
            # Parenthesised: the Mul printer writes a single denominator factor bare (a/x).
            return "(" + "*".join([b] * int(exp)) + ")"
        if exp.is_Integer and -4 <= int(exp) <= -1:
            b = self.parenthesize(base, PRECEDENCE["Mul"])
            return "1.0/(" + "*".join([b] * -int(exp)) + ")"
        return super()._print_Pow(expr)


_PRINTER = _Printer({"user_functions": {"wac_clip": "wac_clip"}})


def _array(name):
    """Target of :func:`_body`: the elements of the C array ``name``."""
    return name + "[{i}] = {value};"


#: Targets of :func:`_body` for a single value: the function's return value, or a local.
_RETURN = "return {value};"


def _pointer(name):
    """Target of :func:`_body`: the double that the C pointer ``name`` points to."""
    return "*" + name + " = {value};"


def _local(name):
    """Target of :func:`_body`: a new ``const double`` local of the function."""
    return "const double " + name + " = {value};"


def _body(groups, indent="    "):
    """C statements computing ``groups`` = [(target, [expressions])] with shared cse.

    A target is a statement template with ``{value}`` (and ``{i}``, the expression's index):
    :func:`_array`, :func:`_pointer`, :func:`_local` or :data:`_RETURN` (last).
    """
    flat = [e for _, exprs in groups for e in exprs]
    temps, reduced = sp.cse(flat, symbols=sp.numbered_symbols("t_"), order="canonical")
    lines = [f"{indent}const double {_PRINTER.doprint(s)} = {_PRINTER.doprint(v)};"
             for s, v in temps]
    values = iter(reduced)
    for target, exprs in groups:
        for i in range(len(exprs)):
            lines.append(indent + target.format(i=i, value=_PRINTER.doprint(next(values))))
    return lines


def _unpack(names, array, indent="    "):
    return [f"{indent}const double {sym} = {array}[{i}];" for i, sym in enumerate(names)]


def _used(lines, symbols):
    text = "\n".join(lines)
    import re
    return [s for s in symbols if re.search(rf"\b{s}\b", text)]


def _function(signature, groups, unpacks, doc, indent="    "):
    body = _body(groups, indent)
    pre = []
    for names, array in unpacks:
        used = set(_used(body, [str(n) for n in names]))
        pre += [f"{indent}const double {n} = {array}[{i}];"
                for i, n in enumerate(map(str, names)) if n in used]
    return [f"/* {doc} */", signature, "{"] + pre + body + ["}", ""]


def _reaction_function(signature, name, targets, unpacks, doc, exprs):
    lines = [f"/* {doc} */", signature, "{", "    if (wheel_reaction) {"]
    for reaction, opener in ((1, None), (0, "    } else {")):
        if opener:
            lines.append(opener)
        groups = [(_array(t), exprs[f"{n}_{reaction}"]) for t, n in zip(targets, name)]
        body = _body(groups, indent="        ")
        for names, array in unpacks:
            used = set(_used(body, [str(n) for n in names]))
            lines += [f"        const double {n} = {array}[{i}];"
                      for i, n in enumerate(map(str, names)) if n in used]
        lines += body
    return lines + ["    }", "}", ""]


_BANNER = ("/* GENERATED by scenarios/packaging/codegen.py from plant/ (sympy {version}); "
           "do not edit.\n * Regenerate: python -m scenarios.packaging.codegen */\n")

_HEADER = """{banner}#ifndef WACROBOT_EQUATIONS_H
#define WACROBOT_EQUATIONS_H

/* p: the 12 physical parameters in plant.PARAMETER_NAMES order:
 *    {pnames}
 * x: the state {xnames} (theta3 relative)
 * u: the torques tau1, tau2 [N.m]
 * wheel_reaction: 0 = tau1 acts on the wheels only (the paper), 1 = the first arm gets -tau1. */

#include <stddef.h>

#define WAC_N_PARAMETERS 12
#define WAC_N_STATES 6
#define WAC_N_INPUTS 2
{pindex}
/* plant.PARAMETERS: initialisers of arrays of the names, units and defaults (Table 2). */
{ptables}
/* plant.integrate: longest RK4 substep accepted [s], most substeps per communication step. */
#define WAC_MAX_SUBSTEP_LIMIT {max_substep_limit!r}
#define WAC_MAX_SUBSTEPS {max_substeps}

/* plant.ParameterSpec.check of every physical parameter, in table order, with its messages:
 * 0 if all are valid, else -1 and the first problem in msg. */
int wac_check_parameters(const double p[12], char *msg, size_t size);
/* plant.check_max_substep: 0 if 0 < max_substep <= WAC_MAX_SUBSTEP_LIMIT, else -1 and msg. */
int wac_check_max_substep(double max_substep, char *msg, size_t size);

/* xdot = f(x, u) (plant.WAcrobotModel.derivatives). */
void wac_derivatives(const double p[12], int wheel_reaction, const double x[6],
                     const double u[2], double xdot[6]);
/* A = df/dx (6x6), B = df/du (6x2), row-major, at any state (not only equilibria). */
void wac_jacobians(const double p[12], int wheel_reaction, const double x[6],
                   const double u[2], double A[36], double B[12]);
/* G(q) = dV/dq [N.m] and dG/dq (3x3 row-major) [N.m/rad]. */
void wac_gravity(const double p[12], const double q[3], double G[3]);
void wac_gravity_jacobian(const double p[12], const double q[3], double dG[9]);
/* Total energy T + V [J] (plant.WAcrobotModel.energy). */
double wac_energy(const double p[12], const double x[6]);
/* dE/dx (6): the energy output's row of the directional derivatives. */
void wac_energy_gradient(const double p[12], const double x[6], double dE[6]);
/* Output map of the plant FMU: theta3_abs = theta2 + theta3 [rad], x = l1 theta1 [m]. */
double wac_theta3_abs(const double x[6]);
double wac_position(const double p[12], const double x[6]);

/* Equilibrium manifold (plant/equilibrium.py). C = (m3 l2 + m2 lc2) / (m3 lc3), eq. 15. */
double wac_parameter_C(const double p[12]);
/* Gravity moments per unit g: first = m3 l2 + m2 lc2 (eq. 13), second = m3 lc3 (eq. 17);
 * C = first / second, bit for bit. */
void wac_manifold_moments(const double p[12], double *first, double *second);
/* Largest |theta2| (first-arm branch) and |theta3_abs| (second-arm branch) with an equilibrium. */
double wac_first_arm_limit(const double p[12]);
double wac_second_arm_limit(const double p[12]);
/* eq = {{theta2, theta3, theta3_abs, tau1, tau2}} of the equilibrium holding the first arm at
 * theta2 (first_arm) or the second arm at the absolute angle theta3_abs (second_arm).
 * Return 0, or -1 (eq untouched) if no equilibrium exists (same 1e-15 slack as plant). */
int wac_equilibrium_first_arm(const double p[12], double theta2, double eq[5]);
int wac_equilibrium_second_arm(const double p[12], double theta3_abs, double eq[5]);
/* d theta3_abs / d theta2 along the first-arm branch; d theta2 / d theta3_abs along the second. */
double wac_first_arm_slope(const double p[12], double theta2);
double wac_second_arm_slope(const double p[12], double theta3_abs);

#endif
"""

_SOURCE_HEAD = """{banner}#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include "wacrobot_equations.h"

/* np.clip(v, -1, 1) of plant/equilibrium.py */
static double wac_clip(double v)
{{
    return v < -1.0 ? -1.0 : (v > 1.0 ? 1.0 : v);
}}

double wac_theta3_abs(const double x[6])
{{
    return x[1] + x[2];
}}

double wac_position(const double p[12], const double x[6])
{{
    return p[WAC_P_l1] * x[0];
}}

/* plant.first_arm_limit / second_arm_limit */
double wac_first_arm_limit(const double p[12])
{{
    const double c = wac_parameter_C(p);
    return c <= 1.0 ? 2.0 * atan(1.0) : asin(1.0 / c);
}}

double wac_second_arm_limit(const double p[12])
{{
    const double c = wac_parameter_C(p);
    return c < 1.0 ? asin(c) : 2.0 * atan(1.0);
}}

"""


#: model identifier -> (slave module, class name) whose declarations the C tables copy.
SLAVES = {
    "WAcrobotPlant": ("fmu_src.slaves.wacrobot_plant_fmu", "WAcrobotPlant"),
    "WAcrobotController": ("fmu_src.slaves.wacrobot_controller_fmu", "WAcrobotController"),
    "WAcrobotReference": ("fmu_src.slaves.wacrobot_reference_fmu", "WAcrobotReference"),
    "WAcrobotWheelErrors": ("fmu_src.slaves.wacrobot_wheel_errors_fmu", "WAcrobotWheelErrors"),
}


#: Variables only the native FMUs have, appended after the pythonfmu ones (value references
#: continue): the Model Exchange state derivatives of the plant. (name, unit, description,
#: state it is the derivative of).
NATIVE_EXTRA_VARIABLES = {
    "WAcrobotPlant": tuple(
        (f"der({state})", unit + "/s" if unit == "rad" else "rad/s2",
         f"Time derivative of {state} (Model Exchange)", state)
        for state, unit in zip(STATE_NAMES, ("rad",) * 3 + ("rad/s",) * 3)),
}


def slave_instance(model_identifier: str):
    """An instance of the pythonfmu slave (its declarations: names, kinds, units, starts).

    Without ``resources`` (not inside an FMU) the foreign-host check has nothing to compare;
    the instance is only read, never run.
    """
    import importlib

    module, cls = SLAVES[model_identifier]
    return getattr(importlib.import_module(module), cls)(instance_name=model_identifier,
                                                         resources=None)


def _c_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def variables_header(model_identifier: str) -> str:
    """``<ModelIdentifier>_variables.h``: value references and the variable table."""
    slave = slave_instance(model_identifier)
    guard = f"WACROBOT_{model_identifier.upper()}_VARIABLES_H"
    lines = [_BANNER.format(version=sp.__version__).rstrip("\n"),
             f"/* Variables of {model_identifier}, in value-reference order, as declared by",
             f" * {SLAVES[model_identifier][0]} (the pythonfmu flavour). */",
             f"#ifndef {guard}", f"#define {guard}", "", '#include "model_api.h"', ""]
    rows = []
    for vr, var in sorted(slave.vars.items()):
        lines.append(f"#define VR_{var.name} {vr}")
        described = type(var).__name__.startswith(("Unit", "Described"))
        kind = type(var).__mro__[1].__name__ if described else type(var).__name__
        ctype = {"Real": "WAC_REAL", "Integer": "WAC_INTEGER", "Boolean": "WAC_BOOLEAN"}[kind]
        start = var.getter()
        start = float(start) if kind == "Real" else int(start)
        rows.append(f"    {{{_c_string(var.name)}, {ctype}, WAC_{var.causality.name.upper()}, "
                    f"WAC_{var.variability.name.upper()}, {float(start)!r}}},")
    for k, (name, _, _, state) in enumerate(NATIVE_EXTRA_VARIABLES.get(model_identifier, ())):
        vr = len(slave.vars) + k
        macro = "VR_der_" + state
        lines.append(f"#define {macro} {vr}   /* {name}: native only */")
        rows.append(f"    {{{_c_string(name)}, WAC_REAL, WAC_LOCAL, WAC_CONTINUOUS, 0.0}},")
    if any(var.name == "mode" for var in slave.vars.values()):
        from controller.modes import c_mode_constants
        lines += ["", "/* Controller modes (controller/modes.py): the Integer parameter mode. */"]
        lines += c_mode_constants()
    if any(var.name == "caught" for var in slave.vars.values()):
        from controller.swingup import CATCH_ENTER, CATCH_LEAVE
        lines += ["", "/* Swing-up catch hysteresis (controller/swingup.py): (angle [rad], rate "
                  "[rad/s], wheel position [m]). */",
                  "#define WAC_SWINGUP_CATCH_ENTER {" + ", ".join(map(repr, CATCH_ENTER)) + "}",
                  "#define WAC_SWINGUP_CATCH_LEAVE {" + ", ".join(map(repr, CATCH_LEAVE)) + "}"]
    lines += ["", f"#define WAC_N_VARIABLES {len(rows)}", "",
              "#ifdef WAC_VARIABLE_TABLE   /* defined by the one source that owns the table */",
              "static const WacVariable wac_variables[WAC_N_VARIABLES] = {"] + rows + [
              "};", "#endif", "", "#endif", ""]
    return "\n".join(lines)


def controller_parameters_header() -> str:
    """``wacrobot_controller_parameters.h``: the defaults of controller.CONTROLLER_PARAMETERS
    (weights) and of the schedule range per tracked arm, as array initialisers."""
    from controller.parameters import CONTROLLER_PARAMETER_DEFAULTS
    from controller.schedule import DEFAULT_SCHEDULE

    q = [CONTROLLER_PARAMETER_DEFAULTS[f"Q{i}"] for i in range(1, 7)]
    r = [CONTROLLER_PARAMETER_DEFAULTS[f"R{i}"] for i in range(1, 3)]
    ranges = "{" + ", ".join(_c_initialiser(DEFAULT_SCHEDULE.get(arm, (0.0, 0.0)))
                             for arm in (0, 1, 2)) + "}"
    return "\n".join([
        _BANNER.format(version=sp.__version__).rstrip("\n"),
        "#ifndef WACROBOT_CONTROLLER_PARAMETERS_H", "#define WACROBOT_CONTROLLER_PARAMETERS_H", "",
        "/* controller.CONTROLLER_PARAMETERS: defaults of Q1..Q6 and R1, R2. */",
        f"#define WAC_CTRL_DEFAULT_Q_INIT {_c_initialiser(q)}",
        f"#define WAC_CTRL_DEFAULT_R_INIT {_c_initialiser(r)}",
        "/* controller.schedule.DEFAULT_SCHEDULE by tracked arm (index 0 unused). */",
        f"#define WAC_CTRL_DEFAULT_RANGE_INIT {ranges}", "", "#endif", ""])


def generate() -> dict:
    """Return {file name: text} of every generated file."""
    files = _equations()
    files[CONTROLLER_HEADER_NAME] = controller_parameters_header()
    for name in SLAVES:
        files[f"{name}_variables.h"] = variables_header(name)
    return files


def _equations() -> dict:
    """The generated header and source of the equations."""
    exprs = _expressions()
    banner = _BANNER.format(version=sp.__version__)
    pindex = "".join(f"#define WAC_P_{n} {i}\n" for i, n in enumerate(PARAMETER_NAMES))
    header = _HEADER.format(banner=banner, pnames=" ".join(PARAMETER_NAMES),
                            xnames=" ".join(STATE_NAMES), pindex=pindex,
                            ptables=_parameter_tables(),
                            max_substep_limit=plant.integrate.MAX_SUBSTEP_LIMIT,
                            max_substeps=plant.integrate.MAX_SUBSTEPS)
    src = [_SOURCE_HEAD.format(banner=banner)]
    lines = []
    px = [(_P, "p"), (_X, "x"), (_U, "u")]
    lines += _reaction_function(
        "void wac_derivatives(const double p[12], int wheel_reaction, const double x[6],\n"
        "                     const double u[2], double xdot[6])",
        ["derivatives"], ["xdot"], px, "plant.WAcrobotModel.derivatives", exprs)
    lines += _reaction_function(
        "void wac_jacobians(const double p[12], int wheel_reaction, const double x[6],\n"
        "                   const double u[2], double A[36], double B[12])",
        ["jac_A", "jac_B"], ["A", "B"], px, "sympy jacobian of plant.WAcrobotModel.derivatives",
        exprs)
    pq = [(_P, "p"), (_X[:3], "q")]
    lines += _function("void wac_gravity(const double p[12], const double q[3], double G[3])",
                       [(_array("G"), exprs["gravity"])], pq, "plant.WAcrobotModel.gravity")
    lines += _function("void wac_gravity_jacobian(const double p[12], const double q[3], "
                       "double dG[9])", [(_array("dG"), exprs["gravity_jacobian"])], pq,
                       "sympy jacobian of G")
    lines += _function("double wac_energy(const double p[12], const double x[6])",
                       [(_RETURN, exprs["energy"])], [(_P, "p"), (_X, "x")],
                       "plant.WAcrobotModel.energy")
    lines += _function("void wac_energy_gradient(const double p[12], const double x[6], "
                       "double dE[6])", [(_array("dE"), exprs["energy_gradient"])],
                       [(_P, "p"), (_X, "x")], "sympy gradient of plant.WAcrobotModel.energy")
    for name, doc in (("parameter_C", "plant.parameter_C"),):
        lines += _scalar("double wac_parameter_C(const double p[12])", exprs[name], [(_P, "p")],
                         doc)
    first, second = sp.fraction(exprs["parameter_C"][0])
    body = _body([(_pointer("first"), [first]), (_pointer("second"), [second])])
    used = set(_used(body, [str(n) for n in _P]))
    lines += ["/* numerator and denominator of plant.parameter_C */",
              "void wac_manifold_moments(const double p[12], double *first, double *second)",
              "{"] + [f"    const double {n} = p[{i}];" for i, n in enumerate(map(str, _P))
                      if n in used] + body + ["}", ""]
    for name, argname in (("first_arm_slope", "theta2"), ("second_arm_slope", "theta3_abs")):
        lines += _scalar(f"double wac_{name}(const double p[12], double {argname})",
                         [exprs[name][0].subs(_ARG, sp.Symbol(argname, real=True))],
                         [(_P, "p")], f"plant.{name}")
    for branch, argname in (("first_arm", "theta2"), ("second_arm", "theta3_abs")):
        arg = sp.Symbol(argname, real=True)
        ratio = exprs[f"{branch}_ratio"][0].subs(_ARG, arg)
        eq = [e.subs(_ARG, arg) for e in exprs[branch]]
        body = _body([(_local("ratio"), [ratio]), (_array("eq_out"), eq)])
        used = set(_used(body, [str(n) for n in _P]))
        pre = [f"    const double {n} = p[{i}];" for i, n in enumerate(map(str, _P)) if n in used]
        # The equilibrium is written only when feasible: compute into a local first.
        lines += [f"/* plant.equilibrium_{branch} */",
                  f"int wac_equilibrium_{branch}(const double p[12], double {argname}, "
                  "double eq[5])", "{", "    double eq_out[5];"] + pre + body + [
                  "    if (!(fabs(ratio) <= 1.0 + 1e-15))",
                  "        return -1;",
                  "    for (int i = 0; i < 5; i++)",
                  "        eq[i] = eq_out[i];",
                  "    return 0;", "}", ""]
    src.append("\n".join(lines + _parameter_checks()))
    return {HEADER_NAME: header, SOURCE_NAME: "".join(src).rstrip("\n") + "\n"}


def _c_initialiser(values) -> str:
    return "{" + ", ".join(_c_string(v) if isinstance(v, str) else repr(float(v))
                           for v in values) + "}"


def _parameter_tables() -> str:
    """``#define``s of initialisers from plant.PARAMETERS (names, units, defaults)."""
    return "\n".join([
        f"#define WAC_PARAMETER_NAMES_INIT {_c_initialiser(p.name for p in PARAMETERS)}",
        f"#define WAC_PARAMETER_UNITS_INIT {_c_initialiser(p.unit for p in PARAMETERS)}",
        f"#define WAC_PARAMETER_DEFAULTS_INIT {_c_initialiser(p.default for p in PARAMETERS)}"])


def _printf(template: str, **fields) -> str:
    """A C string literal of a plant message template: ``fields`` fill it (a number becomes a
    printf conversion by passing its conversion, e.g. ``value="%.17g"``)."""
    return _c_string(template.format(**fields))


def _parameter_checks() -> list:
    """C of wac_check_parameters and wac_check_max_substep, from plant's tables and messages."""
    lines = ["static int wac_refuse(char *msg, size_t size, const char *fmt, ...)", "{",
             "    if (msg && size) {", "        va_list ap;", "        va_start(ap, fmt);",
             "        vsnprintf(msg, size, fmt, ap);", "        va_end(ap);", "    }",
             "    return -1;", "}", "",
             "/* plant.ParameterSpec.check for each of plant.PARAMETERS */",
             "int wac_check_parameters(const double p[12], char *msg, size_t size)", "{"]
    for spec in PARAMETERS:
        v = f"p[WAC_P_{spec.name}]"
        lines.append(f"    if (!isfinite({v}))")
        lines.append(f"        return wac_refuse(msg, size, "
                     f"{_printf(NOT_FINITE_MESSAGE, name=spec.name, value='%g')}, {v});")
        bad = f"{v} < 0.0" if spec.zero_allowed else f"!({v} > 0.0)"
        bound = _printf(BOUND_MESSAGE, name=spec.name, value="%.17g", unit=spec.unit,
                        bound=spec.lower_bound)
        lines += [f"    if ({bad})", f"        return wac_refuse(msg, size, {bound}, {v});"]
        if spec.at_most is not None:
            other = f"p[WAC_P_{spec.at_most}]"
            text = _printf(AT_MOST_MESSAGE, name=spec.name, value="%.17g", unit=spec.unit,
                           other=spec.at_most, limit="%.17g")
            lines += [f"    if ({v} > {other})",
                      f"        return wac_refuse(msg, size, {text}, {v}, {other});"]
    rule = _printf(MAX_SUBSTEP_RULE, value="%g", limit=plant.integrate.MAX_SUBSTEP_LIMIT)
    return lines + [
        "    return 0;", "}", "",
        "/* plant.check_max_substep */",
        "int wac_check_max_substep(double max_substep, char *msg, size_t size)", "{",
        "    if (!(max_substep > 0.0 && max_substep <= WAC_MAX_SUBSTEP_LIMIT))",
        f"        return wac_refuse(msg, size, {rule}, max_substep);",
        "    return 0;", "}", ""]


def _scalar(signature, exprs, unpacks, doc):
    return _function(signature, [(_RETURN, exprs)], unpacks, doc)


def write(out_dir=OUT_DIR) -> list:
    """Write the generated files into ``out_dir``; return their paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, text in generate().items():
        path = out_dir / name
        path.write_text(text, encoding="utf-8")
        paths.append(path)
    return paths


def stale_files(out_dir=OUT_DIR) -> list:
    """Names of the generated files in ``out_dir`` that differ from a fresh generation."""
    out_dir = Path(out_dir)
    stale = []
    for name, text in generate().items():
        path = out_dir / name
        if not path.is_file() or path.read_text(encoding="utf-8") != text:
            stale.append(name)
    return stale


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m scenarios.packaging.codegen",
        description="Generate the native FMUs' C equations from plant/.")
    parser.add_argument("--out", default=str(OUT_DIR), help="output folder (default: %(default)s)")
    parser.add_argument("--check", action="store_true",
                        help="only compare with the files in --out; exit 1 if they differ")
    args = parser.parse_args(argv)
    if args.check:
        stale = stale_files(args.out)
        if stale:
            print(f"generated C is stale: {', '.join(stale)} differ from plant/; "
                  "run python -m scenarios.packaging.codegen", file=sys.stderr)
            return 1
        print("generated C is up to date")
        return 0
    for path in write(args.out):
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
