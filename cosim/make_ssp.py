#!/usr/bin/env python
"""The PSE with two ClimberDrive FMUs as an SSP 1.0 package, and its run in libcosim.

The system is the one of ``OspSystemStructure.xml`` (components, initial values,
connections, step), written in the System Structure and Parameterization standard's
layout: ``SystemStructure.ssd`` (the components with their input and output
connectors, the initial values as each component's inline parameter set, the
connections, the start time and libcosim's fixed-step algorithm as an annotation of the
default experiment) and the FMUs under ``resources/``.

    python cosim/make_ssp.py [-o cosim/PSE_system.ssp] [--workdir DIR] [--osp FILE]
                             [--run SECONDS] [--out results/system_ssp.csv]

Without ``--workdir`` the FMUs are built (preset C) into a temporary directory.
``--run`` then runs the package with libcosim's own SSP loader
(``CosimExecution.from_ssp_file``) to that end time, s, and writes the outputs of every
component at every communication point after the start to ``--out``.
"""
from __future__ import annotations

import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import OSP_FILE, build_system, checked_system, n_steps, read_osp, run_and_write  # noqa: E402

SSP_FILE = Path(__file__).resolve().parent / "PSE_system.ssp"
# the prefixes too are fixed: libcosim's parser reads the SSD by its qualified names
# (``ssd:Component``), not by namespace
NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
      "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
      "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
      "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations"}
OSP_ANNOTATION = "com.opensimulationplatform"
SYSTEM_NAME = "PSE_system"
_CONNECTOR_KINDS = ("input", "output")


def _q(tag: str) -> str:
    prefix, name = tag.split(":")
    return f"{{{NS[prefix]}}}{name}"


def _el(parent: ET.Element, tag: str, **attrs) -> ET.Element:
    return ET.SubElement(parent, _q(tag), {k: str(v) for k, v in attrs.items()})


def _value_text(kind: str, value) -> str:
    if kind == "Real":
        return repr(float(value))       # repr: the shortest text that reads back as the same double
    if kind == "Boolean":
        return "true" if value else "false"
    return str(value)


def system_description(osp: dict) -> bytes:
    """``SystemStructure.ssd`` of the system ``osp`` (as :func:`_common.read_osp` returns it):
    each simulator a component ``resources/<FMU file name>``, with a connector for each
    input and output of its FMU (typed from its modelDescription.xml), its initial values
    as a parameter set, and the connections; start time and base step, s, in the default
    experiment (libcosim's ``osp:FixedStepAlgorithm``), each simulator's step size as its
    ``osp:StepSizeHint``."""
    from fmpy import read_model_description

    for prefix, uri in NS.items():
        ET.register_namespace(prefix, uri)
    root = ET.Element(_q("ssd:SystemStructureDescription"), name=SYSTEM_NAME, version="1.0")
    system = _el(root, "ssd:System", name=SYSTEM_NAME,
                 description="PSE.fmu (preset C) driven by two ClimberDrive.fmu (cosim/OspSystemStructure.xml)")
    elements = _el(system, "ssd:Elements")
    for name, sim in osp["simulators"].items():
        source = Path(sim["source"])
        md = read_model_description(str(source))
        comp = _el(elements, "ssd:Component", name=name, source=f"resources/{source.name}",
                   type="application/x-fmu-sharedlibrary")
        connectors = _el(comp, "ssd:Connectors")
        for v in md.modelVariables:
            if v.causality in _CONNECTOR_KINDS:
                _el(_el(connectors, "ssd:Connector", name=v.name, kind=v.causality), f"ssc:{v.type}")
        if sim["initial"]:
            values = _el(_el(_el(comp, "ssd:ParameterBindings"), "ssd:ParameterBinding"), "ssd:ParameterValues")
            params = _el(_el(values, "ssv:ParameterSet", version="1.0", name=f"{name}_initial"), "ssv:Parameters")
            for var, (kind, value) in sim["initial"].items():
                _el(_el(params, "ssv:Parameter", name=var), f"ssv:{kind}", value=_value_text(kind, value))
        if sim["step"] is not None:
            ann = _el(_el(comp, "ssd:Annotations"), "ssc:Annotation", type=OSP_ANNOTATION)
            _el(ann, "osp:StepSizeHint", value=repr(sim["step"]))
    connections = _el(system, "ssd:Connections")
    for a, av, b, bv in osp["connections"]:
        _el(connections, "ssd:Connection", startElement=a, startConnector=av, endElement=b, endConnector=bv)
    experiment = _el(root, "ssd:DefaultExperiment", startTime=repr(osp["start"]))
    ann = _el(_el(experiment, "ssd:Annotations"), "ssc:Annotation", type=OSP_ANNOTATION)
    _el(_el(ann, "osp:Algorithm"), "osp:FixedStepAlgorithm", baseStepSize=repr(osp["step"]))
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"


def write_ssp(out: str | Path, osp_file: str | Path) -> Path:
    """Write the SSP package of the system ``osp_file`` (whose FMUs must exist next to it):
    ``SystemStructure.ssd`` and each FMU once under ``resources/``.  Written to a
    temporary file and renamed into place.  Returns the package's path."""
    osp = read_osp(osp_file)
    out = Path(out).resolve()
    if out.suffix != ".ssp":
        raise ValueError(f"{out}: an SSP package's file name must end in .ssp")
    ssd = system_description(osp)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".ssp.tmp")
    try:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("SystemStructure.ssd", ssd)
            for source in sorted({Path(s["source"]) for s in osp["simulators"].values()}):
                z.write(source, f"resources/{source.name}")
        tmp.replace(out)
    finally:
        tmp.unlink(missing_ok=True)
    return out


def run_ssp(ssp_file: str | Path, t_end: float, log_level: str = "WARNING"):
    """Run an SSP package with libcosim's SSP loader (its default experiment: start time and
    fixed step) to ``t_end``, s, in one ``simulate_until``, every Real and Integer output
    recorded by a time-series observer.  Returns (names, rows) like
    ``run_libcosim.run_system``: names ``<component>.<variable>``, rows [time, values] at
    every communication point after the start (t0 + h, ..., t_end)."""
    from libcosimpy.CosimEnums import CosimVariableCausality, CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(getattr(CosimLogLevel, log_level))
    with zipfile.ZipFile(ssp_file) as z:
        root = ET.fromstring(z.read("SystemStructure.ssd"))
    experiment = root.find("ssd:DefaultExperiment", NS)
    t0 = float(experiment.get("startTime", "0"))
    h = float(experiment.find(".//osp:FixedStepAlgorithm", NS).get("baseStepSize"))
    components = [c.get("name") for c in root.iterfind("ssd:System/ssd:Elements/ssd:Component", NS)]
    n = n_steps(t_end - t0, h)
    ex = CosimExecution.from_ssp_file(str(ssp_file))
    try:
        obs = CosimObserver.create_time_series(buffer_size=n + 1)
        ex.add_observer(obs)
        kinds = {CosimVariableType.REAL.value: (CosimVariableType.REAL, obs.time_series_real_samples),
                 CosimVariableType.INTEGER.value: (CosimVariableType.INTEGER, obs.time_series_integer_samples)}
        record = []
        for name in components:
            i = ex.slave_index_from_instance_name(name)
            for v in ex.slave_variables(i):
                if v.causality == CosimVariableCausality.OUTPUT.value and v.type in kinds:
                    kind, read = kinds[v.type]
                    if not obs.start_time_series(i, v.reference, kind):
                        raise RuntimeError(f"libcosim cannot observe {name}.{v.name.decode()}")
                    record.append((f"{name}.{v.name.decode()}", i, v.reference, read))
        if not ex.simulate_until(round(t_end * 1e9)):   # libcosim's time points are in ns
            raise RuntimeError(f"libcosim stopped before {t_end} s: {ex.status()}")
        columns, times = [], None
        for _name, i, ref, read in record:
            # steps 1..n: libcosimpy drops the samples of step number 0 when it trims its arrays
            t_ns, steps, values = read(i, ref, 1, n)
            if list(steps) != list(range(1, n + 1)):
                raise RuntimeError(f"libcosim recorded steps {steps[:3]}... of {_name}, not 1..{n}")
            times = times or [x / 1e9 for x in t_ns]
            columns.append([float(x) for x in values])
    finally:
        del ex   # frees the FMU instances now, not at interpreter exit
    return [r[0] for r in record], [[t, *row] for t, row in zip(times, zip(*columns))]


def main(argv=None) -> int:
    import argparse
    import tempfile

    p = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    p.add_argument("-o", "--ssp", default=str(SSP_FILE), help="SSP package to write (default cosim/PSE_system.ssp)")
    p.add_argument("--workdir", help="directory with PSE.fmu and ClimberDrive.fmu (built there if missing)")
    p.add_argument("--osp", default=str(OSP_FILE), help="the system (default: cosim/OspSystemStructure.xml)")
    p.add_argument("--run", type=float, metavar="SECONDS", help="then run the package in libcosim to this end time, s")
    p.add_argument("--out", default="results/system_ssp.csv", help="result CSV of --run")
    args = p.parse_args(argv)
    if not args.ssp.endswith(".ssp"):
        p.error(f"-o {args.ssp}: an SSP package's file name must end in .ssp")
    checked_system(p, args.osp, args.run, "--run")
    with tempfile.TemporaryDirectory(prefix="pse_ssp_") as tmp:
        ssp = write_ssp(args.ssp, build_system(args.workdir or tmp, osp_file=args.osp))
    print(f"wrote {ssp}")
    if args.run is not None:
        run_and_write(run_ssp, ssp, args.run, args.out, "libcosim SSP loader")
    return 0


if __name__ == "__main__":
    sys.exit(main())
