#!/usr/bin/env python3
"""Generate an FMU's modelDescription.xml and C variable headers from its spec.

The spec (``fmu/spec/<Model>.toml``) plus Table 1 (``fmu/spec/table1.toml``)
are the single source of truth for the variables: value references, names,
causality, start values, units, ModelStructure.  CMake runs this script, so
the model description and the C code cannot drift apart.

Usage::

    codegen.py SPEC.toml TABLE1.toml OUT_DIR

writes ``OUT_DIR/modelDescription.xml``, ``OUT_DIR/model_variables.h``
(value-reference macros, for model.c) and ``OUT_DIR/model_variable_table.h``
(the variable table the shared FMI wrapper checks calls against).
"""

import sys
import tomllib
from pathlib import Path
from xml.sax.saxutils import quoteattr

SOURCE_FILES = ["fmi2_wrapper.c", "cosimulation.c", "rosenbrock.c", "model.c"]

# SI base-unit exponents of every unit the specs use (FMI 2.0 UnitDefinitions)
UNITS = {
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "rad/s2": {"rad": 1, "s": -2},
    "kg": {"kg": 1},
    "m": {"m": 1},
    "kg.m2": {"kg": 1, "m": 2},
    "m/s2": {"m": 1, "s": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "N.m/rad": {"kg": 1, "m": 2, "s": -2, "rad": -1},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1},
    "1/s": {"s": -1},
}

# the co-simulation layer's counters, common to every model
INTEGER_VARIABLES = [
    ("integrator_steps", "Accepted internal integrator steps since initialisation"),
    ("integrator_rejected_steps", "Rejected internal integrator steps since initialisation"),
]


class Var:
    def __init__(self, name, causality, variability, initial=None, start=None, unit=None,
                 description="", vmin=None, vmax=None, kind="plain", **extra):
        self.name, self.causality, self.variability = name, causality, variability
        self.initial, self.start, self.unit = initial, start, unit
        self.description, self.min, self.max = description, vmin, vmax
        self.kind = kind  # plain | state | derivative | algebraic
        self.extra = extra
        self.vr = None
        self.index = None  # 1-based index in ModelVariables


def load(spec_path, table1_path):
    spec = tomllib.loads(Path(spec_path).read_text())
    table1 = tomllib.loads(Path(table1_path).read_text())
    if "parameters_from" in spec:
        # share the plant's parameters (start values, tolerance) instead of repeating them
        base = tomllib.loads((Path(spec_path).parent / spec["parameters_from"]).read_text())
        own = {v["name"] for v in spec["variables"]}  # the spec's own definitions win
        shared = [v for v in base["variables"]
                  if v["causality"] == "parameter" and v["name"] not in own]
        spec["variables"] = shared + spec["variables"]
        spec.setdefault("table1", base.get("table1", []))
    reals = []
    for key in spec.get("table1", []):
        row = table1[key]
        reals.append(Var(key, "parameter", "fixed", "exact", float(row["value"]), row.get("unit"),
                         row.get("description", ""), vmin=row.get("min"), vmax=row.get("max")))
    derivatives = []
    for v in spec["variables"]:
        common = dict(unit=v.get("unit"), description=v.get("description", ""),
                      vmin=v.get("min"), vmax=v.get("max"))
        caus = v["causality"]
        if caus == "parameter":
            reals.append(Var(v["name"], caus, "fixed", "exact", float(v["start"]), **common))
        elif caus == "input":
            reals.append(Var(v["name"], caus, "continuous", None, float(v.get("start", 0.0)),
                             **common))
        elif caus == "output" and "state" in v:
            state = Var(v["name"], caus, "continuous", "calculated", kind="state",
                        start_parameter=v["state"], **common)
            reals.append(state)
            der_unit = {"rad": "rad/s", "rad/s": "rad/s2"}.get(v.get("unit"))
            derivatives.append(Var(v["derivative_name"], "local", "continuous", "calculated",
                                   unit=der_unit, description=f"Time derivative of {v['name']}",
                                   kind="derivative", state=state, depends=v["derivative_depends"]))
        elif caus == "output" and v.get("algebraic"):
            reals.append(Var(v["name"], caus, "continuous", "calculated", kind="algebraic",
                             depends=v["depends"], **common))
        else:
            raise ValueError(f"{spec_path}: variable {v['name']!r}: unsupported causality/kind")
    reals += derivatives
    ints = [Var(n, "local", "discrete", "calculated", description=d) for n, d in INTEGER_VARIABLES]
    for i, v in enumerate(reals):
        v.vr = i
    for i, v in enumerate(ints):
        v.vr = i
    for i, v in enumerate(reals + ints):
        v.index = i + 1
    names = [v.name for v in reals + ints]
    if len(set(names)) != len(names):
        raise ValueError(f"{spec_path}: duplicate variable names")
    return spec, reals, ints


def fmt(x):
    return repr(float(x))


def model_description(spec, reals, ints):
    by_name = {v.name: v for v in reals}
    ident = spec["model_identifier"]
    out = ['<?xml version="1.0" encoding="UTF-8"?>']
    out.append(f'<fmiModelDescription fmiVersion="2.0" modelName={quoteattr(ident)} '
               f'guid={quoteattr(spec["guid"])} description={quoteattr(spec["description"])} '
               'generationTool="iwip-ilc fmu/codegen.py" variableNamingConvention="flat" '
               'numberOfEventIndicators="0">')
    sources = "".join(f'      <File name="{f}"/>\n' for f in SOURCE_FILES)
    caps = ('canGetAndSetFMUstate="true" canSerializeFMUstate="true" '
            'providesDirectionalDerivative="true" canNotUseMemoryManagementFunctions="true"')
    out.append(f'  <ModelExchange modelIdentifier="{ident}" '
               'completedIntegratorStepNotNeeded="true" '
               f'{caps}>\n    <SourceFiles>\n{sources}    </SourceFiles>\n  </ModelExchange>')
    out.append(f'  <CoSimulation modelIdentifier="{ident}" '
               'canHandleVariableCommunicationStepSize="true" '
               f'canInterpolateInputs="true" maxOutputDerivativeOrder="0" {caps}>\n'
               f'    <SourceFiles>\n{sources}    </SourceFiles>\n  </CoSimulation>')
    used = sorted({v.unit for v in reals if v.unit})
    out.append("  <UnitDefinitions>")
    for u in used:
        exps = " ".join(f'{k}="{e}"' for k, e in UNITS[u].items())
        out.append(f'    <Unit name="{u}"><BaseUnit {exps}/></Unit>')
    out.append("  </UnitDefinitions>")
    out.append("  <LogCategories>\n"
               '    <Category name="logStatusError" description="Errors: bad arguments, '
               'calls in the wrong state, integration failures"/>\n'
               '    <Category name="logStatusWarning" description="Warnings"/>\n'
               '    <Category name="logAll" description="Every FMI call (when logging is on)"/>\n'
               "  </LogCategories>")
    tolerance = next(v.start for v in reals if v.name == "rel_tolerance")
    out.append(f'  <DefaultExperiment startTime="0" stopTime="3" tolerance="{tolerance!r}" '
               'stepSize="0.001"/>')
    out.append("  <ModelVariables>")
    for v in reals + ints:
        attrs = (f'name={quoteattr(v.name)} valueReference="{v.vr}" causality="{v.causality}" '
                 f'variability="{v.variability}"')
        if v.initial:
            attrs += f' initial="{v.initial}"'
        attrs += f" description={quoteattr(v.description)}"
        if v in ints:
            out.append(f"    <!-- index {v.index} -->\n"
                       f"    <ScalarVariable {attrs}><Integer/></ScalarVariable>")
            continue
        real = ""
        if v.start is not None:
            real += f' start="{fmt(v.start)}"'
        if v.unit:
            real += f' unit="{v.unit}"'
        if v.min is not None:
            real += f' min="{fmt(v.min)}"'
        if v.max is not None:
            real += f' max="{fmt(v.max)}"'
        if v.kind == "derivative":
            real += f' derivative="{v.extra["state"].index}"'
        out.append(f"    <!-- index {v.index} -->\n"
                   f"    <ScalarVariable {attrs}><Real{real}/></ScalarVariable>")
    out.append("  </ModelVariables>")

    def deps(names):
        return " ".join(str(i) for i in sorted(by_name[n].index for n in names))

    out.append("  <ModelStructure>\n    <Outputs>")
    for v in reals:
        if v.causality == "output":
            d = v.name if v.kind == "state" else None
            dep = deps([d]) if d else deps(v.extra["depends"])
            out.append(f'      <Unknown index="{v.index}" dependencies="{dep}"/>')
    out.append("    </Outputs>\n    <Derivatives>")
    for v in reals:
        if v.kind == "derivative":
            dep = deps(v.extra["depends"])
            out.append(f'      <Unknown index="{v.index}" dependencies="{dep}"/>')
    out.append("    </Derivatives>\n    <InitialUnknowns>")
    for v in reals:
        if v.causality == "output" or v.kind == "derivative":
            out.append(f'      <Unknown index="{v.index}"/>')
    out.append("    </InitialUnknowns>\n  </ModelStructure>\n</fmiModelDescription>\n")
    return "\n".join(out)


def c_name(v):
    return "VR_" + v.name.upper()


def headers(spec, reals, ints):
    ident = spec["model_identifier"]
    states = [v for v in reals if v.kind == "state"]
    inputs = [v for v in reals if v.causality == "input"]
    alg = [v for v in reals if v.kind == "algebraic"]
    ders = [v for v in reals if v.kind == "derivative"]
    by_name = {v.name: v for v in reals}
    h = [f"/* Generated by fmu/codegen.py from fmu/spec/{ident}.toml: do not edit. */",
         "#ifndef MODEL_VARIABLES_H", "#define MODEL_VARIABLES_H", "",
         f'#define MODEL_NAME "{ident}"', f'#define MODEL_GUID "{spec["guid"]}"',
         f"#define NUM_REALS {len(reals)}", f"#define NUM_INTEGERS {len(ints)}",
         f"#define NUM_STATES {len(states)}", f"#define NUM_INPUTS {len(inputs)}",
         f"#define NUM_ALGEBRAIC_OUTPUTS {len(alg)}", ""]
    h += [f"#define {c_name(v)} {v.vr}" for v in reals]
    h += [f"#define {c_name(v)} {v.vr}" for v in ints]
    h += ["", "/* position of each state in the state vector x, and of each input in u */"]
    h += [f"#define X_{v.name.upper()} {i}" for i, v in enumerate(states)]
    h += [f"#define U_{v.name.upper()} {i}" for i, v in enumerate(inputs)]
    h += [f"#define Y_{v.name.upper()} {i}" for i, v in enumerate(alg)]
    h += ["", "#endif", ""]

    caus = {"parameter": "CAUSALITY_PARAMETER", "input": "CAUSALITY_INPUT",
            "output": "CAUSALITY_OUTPUT", "local": "CAUSALITY_LOCAL"}
    var = {"fixed": "VARIABILITY_FIXED", "tunable": "VARIABILITY_TUNABLE",
           "continuous": "VARIABILITY_CONTINUOUS", "discrete": "VARIABILITY_DISCRETE"}

    def num(x, default):
        return fmt(x) if x is not None else default

    t = [f"/* Generated by fmu/codegen.py from fmu/spec/{ident}.toml: do not edit. */",
         '#include "model_variables.h"', '#include "variable_info.h"', "",
         "const VariableInfo REAL_VARIABLES[NUM_REALS] = {"]
    for v in reals:
        t.append(f'    {{"{v.name}", {caus[v.causality]}, {var[v.variability]}, '
                 f'{1 if v.initial == "calculated" else 0}, {num(v.start, "0.0")}, '
                 f'{num(v.min, "-INFINITY")}, {num(v.max, "INFINITY")}}},')
    t.append("};")
    t.append("const char *const INTEGER_VARIABLE_NAMES[NUM_INTEGERS] = {"
             + ", ".join(f'"{v.name}"' for v in ints) + "};")

    def arr(name, vals):
        vals = vals or [0]
        return f"const fmi2ValueReference {name}[] = {{{', '.join(map(str, vals))}}};"

    t.append(arr("STATE_VRS", [v.vr for v in states]))
    t.append(arr("STATE_START_VRS", [by_name[v.extra["start_parameter"]].vr for v in states]))
    t.append(arr("DERIVATIVE_VRS", [d.vr for d in ders]))
    t.append(arr("INPUT_VRS", [v.vr for v in inputs]))
    t.append(arr("ALGEBRAIC_OUTPUT_VRS", [v.vr for v in alg]))
    t.append("")
    return "\n".join(h), "\n".join(t)


def main(argv):
    if len(argv) != 4:
        print(__doc__, file=sys.stderr)
        return 2
    spec, reals, ints = load(argv[1], argv[2])
    out = Path(argv[3])
    out.mkdir(parents=True, exist_ok=True)
    (out / "modelDescription.xml").write_text(model_description(spec, reals, ints))
    h, t = headers(spec, reals, ints)
    (out / "model_variables.h").write_text(h)
    (out / "model_variable_table.h").write_text(t)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
