"""Build ``PSE.fmu`` (and the example ``ClimberDrive.fmu``): FMI 2.0 or 3.0 co-simulation, out of process.

:func:`build_fmu`, :func:`build_drive_fmu`; the command line (``pse fmu build``,
``build-drive``, ``crosscheck``) is :mod:`pse_fmu.cli`.

What goes into PSE.fmu (docs/fmu.md):
- ``binaries/linux64/<model>.so`` (FMI 3.0: ``binaries/x86_64-linux/``): the core
  ``fmu/shim/pse_fmu_shim.c`` with the API layer ``pse_fmi2.c`` or ``pse_fmi3.c``,
  compiled here with gcc; it starts one worker process per instance and forwards the FMI
  calls to it;
- ``resources/worker/``: ``worker.py`` (``fmu/worker.py``), the slave (``slave.py``),
  the modules of their parts (``worker_*.py``, ``slave_*.py``), ``worker.json`` (which
  class), ``interpreter.txt`` (the Python to run it) and ``guid.txt`` (the FMU's guid,
  the identity of its serialized states);
- ``resources/scenario.toml``: the scenario, defaults filled in (the FMU's parameters
  start from it);
- ``resources/python/pse_taichi/``: the sources of the model package (the worker imports
  this copy);
- with ``--bundle``: ``resources/python-env/``, a relocatable Python with the packages.

``--in-process`` builds PythonFMU 0.7.0's FMU from the same slave instead (the model
runs in the host's process; ``resources/pse_slave_<hash>.py`` under a module name unique
to its sources).

modelDescription.xml is PythonFMU's (``Fmi2Slave.to_xml``), post-processed: unit
definitions (rad with display unit deg, m, m/s, N, kg, s, Pa, kg/m3, m2),
unit/displayUnit/min/max per variable, outputs without direct feedthrough
(``dependencies=""``), the calculated parameter ``tether.EA`` in InitialUnknowns.  The
FMI 3.0 one is that FMI 2.0 description in FMI 3.0's schema (:func:`_fmi3_description`):
one list of variables, with the same names, value references, start values, units and
ranges.
"""
from __future__ import annotations

import hashlib
import json
import shutil
import sys
import tempfile
import zipfile
from pathlib import Path
from xml.dom import minidom
from xml.etree import ElementTree as ET

HERE = Path(__file__).resolve().parent
SLAVE_TEMPLATE = HERE / "slave.py"
DRIVE_TEMPLATE = HERE / "drive_slave.py"
WORKER_SOURCE = HERE / "worker.py"
# the modules each of them imports from beside it (copied with it into the FMU)
SLAVE_PARTS = tuple(HERE / f"{m}.py" for m in ("slave_parameters", "slave_variables", "slave_states"))
WORKER_PARTS = tuple(HERE / f"{m}.py" for m in ("worker_protocol", "worker_transport", "worker_snapshot",
                                               "worker_states"))
SHIM_DIR = HERE / "shim"
# the binary's sources per FMI version: the shared core and the version's API layer
SHIM_SOURCES = {2: ("pse_fmu_shim.c", "pse_fmi2.c"), 3: ("pse_fmu_shim.c", "pse_fmi3.c")}
FMI_VERSIONS = (2, 3)
# where the binary goes in the FMU (the platform folder names of the two standards)
BINARY_DIR = {2: "binaries/linux64", 3: "binaries/x86_64-linux"}

# name -> (base-unit exponents, display units {name: factor})
UNITS = {
    "m": ({"m": 1}, {}),
    "m/s": ({"m": 1, "s": -1}, {}),
    "s": ({"s": 1}, {}),
    "kg": ({"kg": 1}, {}),
    "N": ({"kg": 1, "m": 1, "s": -2}, {}),
    "Pa": ({"kg": 1, "m": -1, "s": -2}, {}),
    "kg/m3": ({"kg": 1, "m": -3}, {}),
    "m2": ({"m": 2}, {}),
    "m/s2": ({"m": 1, "s": -2}, {}),
    "rad": ({"rad": 1}, {"deg": 57.29577951308232}),
}


def _package_sources(dest: Path) -> Path:
    """Copy the pse_taichi package (sources and presets, no caches) to dest/pse_taichi."""
    import pse_taichi

    src = Path(pse_taichi.__file__).resolve().parent
    out = dest / "pse_taichi"
    shutil.copytree(src, out, ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "*.so", "*.egg-info"))
    return out


def _tree_hash(paths: list[Path]) -> str:
    h = hashlib.sha1()
    for root in paths:
        files = [root] if root.is_file() else sorted(p for p in root.rglob("*") if p.is_file())
        for f in files:
            h.update(f.name.encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:12]


def _pythonfmu_build(script: Path, out_path: Path, project_files: list[Path]) -> Path:
    """FmuBuilder.build_FMU, undoing what it leaves in this process (sys.path, sys.modules)."""
    from pythonfmu.builder import FmuBuilder

    saved_path = list(sys.path)
    try:
        return Path(FmuBuilder.build_FMU(script, dest=out_path, project_files=project_files,
                                         canGetAndSetFMUstate=True, canSerializeFMUstate=True,
                                         canHandleVariableCommunicationStepSize=True))
    finally:
        sys.path[:] = saved_path
        parts = f"{script.stem}_parts"       # the slave's parts (slave._part)
        for name in [m for m in sys.modules if m in (script.stem, parts) or m.startswith(parts + ".")]:
            del sys.modules[name]


def _describe(root: ET.Element, meta: dict[str, dict[str, str]], initial_unknowns: dict[str, list[str]],
              descriptions: dict[str, str] | None = None) -> bytes:
    """modelDescription.xml from PythonFMU's XML tree: units, ranges, ModelStructure."""
    if descriptions:
        root.attrib.update(descriptions)
    used = set()
    variables = root.find("ModelVariables")
    index = {}
    for n, sv in enumerate(variables.findall("ScalarVariable"), start=1):
        name = sv.get("name")
        index[name] = n
        child = sv[0]
        for k, v in meta.get(name, {}).items():
            child.set(k, v)
            if k == "unit":
                used.add(v)
    # UnitDefinitions right after CoSimulation (schema order)
    if used:
        ud = ET.Element("UnitDefinitions")
        for u in sorted(used):
            base, display = UNITS[u]
            ue = ET.SubElement(ud, "Unit", name=u)
            ET.SubElement(ue, "BaseUnit", {k: str(v) for k, v in base.items()})
            for dn, factor in display.items():
                ET.SubElement(ue, "DisplayUnit", name=dn, factor=repr(factor))
        pos = list(root).index(root.find("CoSimulation")) + 1
        root.insert(pos, ud)
    ms = root.find("ModelStructure")
    outs = ms.find("Outputs")
    if outs is not None:
        for u in outs.findall("Unknown"):
            u.set("dependencies", "")   # outputs change only in doStep: no direct feedthrough
    if initial_unknowns:
        iu = ET.SubElement(ms, "InitialUnknowns")
        for name, deps in sorted(initial_unknowns.items(), key=lambda kv: index[kv[0]]):
            ET.SubElement(iu, "Unknown", index=str(index[name]),
                          dependencies=" ".join(str(index[d]) for d in deps),
                          dependenciesKind=" ".join("dependent" for _ in deps))
    return _pretty(root)


def _pretty(root: ET.Element) -> bytes:
    text = minidom.parseString(ET.tostring(root, encoding="utf-8")).toprettyxml(indent="  ", encoding="UTF-8")
    return b"\n".join(line for line in text.splitlines() if line.strip()) + b"\n"


# FMI 2.0 type elements -> FMI 3.0 variable elements
_FMI3_TYPES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String"}


TIME_NAME = "time"   # FMI 3.0's independent variable


def _fmi3_description(md2: ET.Element, time_vr: int) -> bytes:
    """The FMI 3.0 modelDescription.xml of the FMU whose FMI 2.0 one is ``md2`` (from
    :func:`_describe`): the same variables (names, value references, causality,
    variability, initial, start values, units, ranges, descriptions), units, log
    categories, default experiment and dependencies, in FMI 3.0's schema:
    ``instantiationToken`` for the guid, ``Float64``/``Int32``/``Boolean``/``String``
    elements, String start values as ``<Start value=...>``, ModelStructure by value
    reference.  Texts that name FMI 2.0 calls use FMI 3.0's (``worker.fmi3_text``).
    FMI 3.0 asks for one independent variable: ``time`` (s), value reference ``time_vr``,
    which the worker answers with the FMU's current time (worker.json ``time_vr``)."""
    import copy

    from .worker import fmi3_text

    root = ET.Element("fmiModelDescription", fmiVersion="3.0", modelName=md2.get("modelName"),
                      instantiationToken=md2.get("guid"))
    for k in ("description", "author", "version", "copyright", "license", "generationTool",
              "generationDateAndTime", "variableNamingConvention"):
        if md2.get(k) is not None:
            root.set(k, fmi3_text(md2.get(k)) if k == "description" else md2.get(k))
    cs2 = md2.find("CoSimulation")
    ET.SubElement(root, "CoSimulation", {
        "modelIdentifier": cs2.get("modelIdentifier"), "needsExecutionTool": cs2.get("needsExecutionTool", "false"),
        "canBeInstantiatedOnlyOncePerProcess": cs2.get("canBeInstantiatedOnlyOncePerProcess", "false"),
        "canGetAndSetFMUState": cs2.get("canGetAndSetFMUstate", "false"),
        "canSerializeFMUState": cs2.get("canSerializeFMUstate", "false"),
        "providesDirectionalDerivatives": "false", "providesAdjointDerivatives": "false",
        "providesPerElementDependencies": "false",
        "canHandleVariableCommunicationStepSize": cs2.get("canHandleVariableCommunicationStepSize", "false"),
        "maxOutputDerivativeOrder": "0", "providesIntermediateUpdate": "false", "mightReturnEarlyFromDoStep": "false",
        "canReturnEarlyAfterIntermediateUpdate": "false", "hasEventMode": "false",
        "providesEvaluateDiscreteStates": "false"})
    units = md2.find("UnitDefinitions")
    units = copy.deepcopy(units) if units is not None else ET.Element("UnitDefinitions")
    if not any(u.get("name") == "s" for u in units):
        ET.SubElement(ET.SubElement(units, "Unit", name="s"), "BaseUnit", s="1")
    root.append(units)
    for tag in ("LogCategories", "DefaultExperiment"):
        el = md2.find(tag)
        if el is not None:
            el = copy.deepcopy(el)
            for e in el.iter():
                if e.get("description"):
                    e.set("description", fmi3_text(e.get("description")))
            root.append(el)
    mv = ET.SubElement(root, "ModelVariables")
    ET.SubElement(mv, "Float64", name=TIME_NAME, valueReference=str(time_vr), causality="independent",
                  variability="continuous", unit="s", description="simulation time, s")
    vr_of_index = {}
    for n, sv in enumerate(md2.find("ModelVariables").findall("ScalarVariable"), start=1):
        kind = sv[0]
        if kind.tag not in _FMI3_TYPES:
            raise ValueError(f"{sv.get('name')}: no FMI 3.0 type for an FMI 2.0 {kind.tag}")
        vr_of_index[str(n)] = sv.get("valueReference")
        attrs = {k: v for k, v in sv.attrib.items() if k != "canHandleMultipleSetPerTimeInstant"}
        if attrs.get("description"):
            attrs["description"] = fmi3_text(attrs["description"])
        typed = dict(kind.attrib)
        start = typed.pop("start", None) if kind.tag == "String" else None
        v = ET.SubElement(mv, _FMI3_TYPES[kind.tag], {**attrs, **typed})
        if start is not None:
            ET.SubElement(v, "Start", value=start)
    ms = ET.SubElement(root, "ModelStructure")
    ms2 = md2.find("ModelStructure")

    def unknowns(section: str, tag: str) -> None:
        el = ms2.find(section)
        for u in [] if el is None else el.findall("Unknown"):
            a = {"valueReference": vr_of_index[u.get("index")]}
            if u.get("dependencies") is not None:
                a["dependencies"] = " ".join(vr_of_index[i] for i in u.get("dependencies").split())
            if u.get("dependenciesKind"):
                a["dependenciesKind"] = u.get("dependenciesKind")
            ET.SubElement(ms, tag, a)

    unknowns("Outputs", "Output")
    unknowns("InitialUnknowns", "InitialUnknown")
    return _pretty(root)


def _postprocess(fmu: Path, meta: dict[str, dict[str, str]], initial_unknowns: dict[str, list[str]],
                 descriptions: dict[str, str] | None = None) -> None:
    """Rewrite modelDescription.xml inside a PythonFMU-built FMU (see :func:`_describe`)."""
    with zipfile.ZipFile(fmu) as z:
        entries = [(i, z.read(i.filename)) for i in z.infolist()]
    md = next(data for i, data in entries if i.filename == "modelDescription.xml")
    text = _describe(ET.fromstring(md), meta, initial_unknowns, descriptions)
    tmp = fmu.with_suffix(".fmu.tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        for info, data in entries:
            z.writestr(info.filename, text if info.filename == "modelDescription.xml" else data,
                       compress_type=zipfile.ZIP_DEFLATED)
    tmp.replace(fmu)


# ----------------------------------------------------------------- out-of-process FMUs
def fmi_headers(fmi_version: int = 2) -> Path:
    """The folder of the FMI 2.0 or 3.0 standard headers (fmpy ships them)."""
    import fmpy

    d = Path(fmpy.__file__).resolve().parent / "c-code"
    if not (d / f"fmi{fmi_version}Functions.h").is_file():
        raise RuntimeError(f"the FMI {fmi_version}.0 headers are missing from fmpy ({d})")
    return d


def compile_shim(out: Path, fmi_version: int = 2) -> Path:
    """Compile the FMU binary (fmu/shim: the core and the FMI ``fmi_version`` API layer)
    to ``out`` with the system C compiler."""
    import os
    import platform
    import subprocess

    if platform.system() != "Linux" or platform.machine() not in ("x86_64", "AMD64"):
        raise RuntimeError(f"the out-of-process FMU is built for linux64 only (this is {platform.system()} "
                           f"{platform.machine()}); use --in-process")
    cc = os.environ.get("CC") or shutil.which("gcc") or shutil.which("cc")
    if not cc:
        raise RuntimeError("no C compiler: the FMU binary is compiled with gcc (apt-get install gcc), "
                           "or set CC")
    out.parent.mkdir(parents=True, exist_ok=True)
    headers = fmi_headers(fmi_version)
    sources = [SHIM_DIR / s for s in SHIM_SOURCES[fmi_version]]
    flags = ["-shared", "-fPIC", "-O2", "-fvisibility=hidden", "-Wall"]
    libs = ["-pthread", "-ldl"]   # the idle-worker watcher thread, dladdr/dlopen (in libc from glibc 2.34)
    # the binary is the same for every FMU of one FMI version: compiled once per compiler,
    # flags and sources, then copied from the cache (a second of the compiler per build)
    compiler = Path(shutil.which(cc) or cc).resolve()
    key = hashlib.sha1(repr((str(compiler), compiler.stat().st_mtime_ns if compiler.exists() else 0,
                             flags, libs)).encode())
    for f in [*sources, *sorted(SHIM_DIR.glob("*.h")), *sorted(headers.glob("*.h"))]:
        key.update(f.name.encode() + b"\0" + f.read_bytes())
    from .slave import cache_dir

    cached = Path(cache_dir()) / f"shim-fmi{fmi_version}-{key.hexdigest()}.so"
    if cached.is_file():
        shutil.copyfile(cached, out)
        return out
    cmd = [cc, *flags, f"-I{headers}", *map(str, sources), "-o", str(out), *libs]
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        raise RuntimeError(f"compiling the FMU binary failed: {' '.join(cmd)}\n{p.stderr}")
    from pse_taichi.io import atomic_write

    try:   # by a rename, so that no build copies a half-written binary
        atomic_write(cached, out.read_bytes())
    except OSError:   # a cache that cannot be written costs the next build the compiler's second
        pass
    return out


def _write_out_of_process(out_path: Path, inst, model_identifier: str, slave_file: Path, class_name: str,
                          resources: list[Path], interpreter: str, descriptions: dict[str, str] | None,
                          fmi_version: int = 2, slave_parts: tuple[Path, ...] = ()) -> Path:
    """Write an out-of-process FMU of FMI version ``fmi_version`` (2 or 3): the C shim,
    the worker and its parts, ``slave_file`` and its ``slave_parts``, and ``resources``."""
    options = {"canHandleVariableCommunicationStepSize": True, "canGetAndSetFMUstate": True,
               "canSerializeFMUstate": True, "needsExecutionTool": True}
    from pse_taichi import __version__

    from .worker import GUID_FILE

    root = inst.to_xml(options)
    root.set("generationTool", f"pse-taichi {__version__}")
    cs = root.find("CoSimulation")
    cs.set("modelIdentifier", model_identifier)
    # the binary allocates with malloc: it never uses the host's memory callbacks
    cs.set("canNotUseMemoryManagementFunctions", "true")
    md = _describe(root, inst.variable_metadata(), inst.initial_unknowns() if hasattr(inst, "initial_unknowns") else {},
                   descriptions)
    config = {"module": slave_file.stem, "class": class_name}
    if fmi_version == 3:
        config["time_vr"] = max(inst.vars) + 1           # after the slave's own value references
        md = _fmi3_description(ET.fromstring(md), config["time_vr"])
    module = slave_file.stem
    tmp = out_path.with_name(out_path.name + ".tmp")
    with tempfile.TemporaryDirectory(prefix="pse_fmu_bin_") as b:
        so = compile_shim(Path(b) / f"{model_identifier}.so", fmi_version)
        try:
            with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
                z.writestr("modelDescription.xml", md)
                z.write(so, f"{BINARY_DIR[fmi_version]}/{model_identifier}.so")
                z.write(WORKER_SOURCE, "resources/worker/worker.py")
                z.write(slave_file, f"resources/worker/{module}.py")
                for part in WORKER_PARTS + slave_parts:
                    z.write(part, f"resources/worker/{part.name}")
                z.writestr("resources/worker/worker.json", json.dumps(config) + "\n")
                z.writestr("resources/worker/interpreter.txt", interpreter + "\n")
                # the identity of the FMU's serialized states (fmu/worker.py, seal_state)
                z.writestr(f"resources/worker/{GUID_FILE}", root.get("guid") + "\n")
                for r in resources:
                    files = [r] if r.is_file() else sorted(p for p in r.rglob("*") if p.is_file() and not p.is_symlink())
                    for f in files:
                        z.write(f, "resources/" + str(f.relative_to(r.parent)))
            tmp.replace(out_path)
        finally:
            tmp.unlink(missing_ok=True)
    return out_path


BUNDLE_ENV = "python-env"
# parts of the standard library a worker never imports
_STDLIB_SKIP = {"site-packages", "test", "tests", "idlelib", "tkinter", "turtledemo", "ensurepip", "lib2to3",
                "pydoc_data", "__pycache__", "venv"}

_IMPORTS = r"""
import importlib.metadata as md, json, sys
sys.path.insert(0, sys.argv[2])
import slave
s = slave.PSE(instance_name="bundle", resources=sys.argv[1], out_of_process=True)
if s._failed:
    raise SystemExit(s._failed)
top = {m.split(".")[0] for m in sys.modules}
dists = md.packages_distributions()
print(json.dumps(sorted({d for t in top for d in dists.get(t, [])})))
"""


def _dist_closure(names: list[str]) -> list:
    """The installed distributions ``names`` and what they require (extras left out)."""
    import importlib.metadata as md
    import re

    try:
        from packaging.markers import Marker
    except ImportError:  # pragma: no cover
        Marker = None
    seen, todo, out = set(), list(names), []
    while todo:
        n = re.split(r"[\s;<>=!~\[(]", todo.pop(), maxsplit=1)[0].lower().replace("_", "-")
        if not n or n in seen:
            continue
        seen.add(n)
        try:
            d = md.distribution(n)
        except md.PackageNotFoundError:
            continue
        out.append(d)
        for req in d.requires or []:
            name, _, marker = req.partition(";")
            if "extra" in marker:
                continue
            if marker.strip() and Marker is not None and not Marker(marker.strip()).evaluate():
                continue
            todo.append(name)
    return out


def _bundle_env(stage: Path) -> Path:
    """A relocatable Python inside the FMU: this interpreter's binary, libpython, the
    standard library (less tests and GUI), and the distributions the worker imports
    (found by running the slave once, plus what they require)."""
    import subprocess
    import sysconfig

    env = stage / BUNDLE_ENV
    ver = f"python{sys.version_info.major}.{sys.version_info.minor}"
    exe = Path(sys.executable).resolve()
    (env / "bin").mkdir(parents=True)
    shutil.copy2(exe, env / "bin" / ver)
    lib = env / "lib"
    lib.mkdir()
    if sysconfig.get_config_var("Py_ENABLE_SHARED"):
        so = Path(sysconfig.get_config_var("LIBDIR")) / sysconfig.get_config_var("INSTSONAME")
        shutil.copy2(so.resolve(), lib / so.name)
    stdlib = Path(sysconfig.get_paths(vars={"base": sys.base_prefix, "installed_base": sys.base_prefix})["stdlib"])
    shutil.copytree(stdlib, lib / ver, ignore=lambda d, names: [
        n for n in names if n in _STDLIB_SKIP or n.startswith("config-") or n.endswith(".pyc")])
    site = lib / ver / "site-packages"
    site.mkdir()
    p = subprocess.run([sys.executable, "-E", "-s", "-c", _IMPORTS, str(stage), str(HERE)], capture_output=True, text=True,
                       env={**__import__("os").environ, "TI_SKIP_VERSION_CHECK": "ON"})
    if p.returncode != 0:
        raise RuntimeError(f"--bundle: running the slave to find its imports failed:\n{p.stderr[-3000:]}")
    # not the project itself (its sources are in resources/python) nor the packaging tools
    wanted = [d for d in json.loads(p.stdout.strip().splitlines()[-1]) if d not in ("pse-taichi", "setuptools", "pip")]
    for d in _dist_closure(wanted + ["taichi", "numpy", "scipy", "pythonfmu"]):
        root = Path(d.locate_file(""))
        for f in d.files or []:
            src = root / f
            if f.parts[0] == ".." or "__pycache__" in f.parts or f.suffix == ".pyc" or not src.is_file():
                continue
            dst = site / f
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dst)
    return env / "bin" / ver


def _interpreter(python: str | None) -> str:
    """The interpreter the worker runs under: ``python`` or the one running this build."""
    import os

    exe = python or sys.executable
    if not exe or not os.access(exe, os.X_OK):
        raise ValueError(f"Python interpreter {exe!r} does not exist or is not executable")
    return str(Path(exe).absolute())   # not resolved: a virtual environment's python is a symlink


def build_fmu(scenario_name_or_path: str | Path = "C", out_path: str | Path = "PSE.fmu",
              overrides: dict | list | None = None, model_name: str = "PSE", in_process: bool = False,
              python: str | None = None, bundle: bool = False, fmi_version: int = 2) -> Path:
    """Build the PSE co-simulation FMU for a preset name or scenario TOML file.

    ``overrides`` (``{"tether.length": 1e6}`` or ``["climber.1.speed=50"]``) are applied
    first.  The scenario's climber speeds become the start values of the speed inputs;
    each ``[[reel]]`` end has a rate input, at 0 (the reel at rest) to start.
    What drives the climbers and reels is the FMU's parameter ``schedule``: "inputs" (the
    speed and rate inputs; the scenario's delays are not used) or "scenario" (the
    scenario's own schedules and reel profiles), whose start value is "scenario" where a climber has a profile or an accel
    trapezoid.  Returns the FMU path.
    Raises ``ScenarioError`` for a bad scenario.

    The default is the out-of-process FMU (a C binary and one worker process per
    instance running ``python`` (default: this interpreter); docs/fmu.md);
    ``in_process=True`` builds the PythonFMU FMU that runs the model inside the host.
    ``bundle=True`` puts a relocatable copy of this interpreter, its standard library and
    the packages the worker imports into ``resources/python-env`` (Linux; hundreds of MB):
    the FMU then runs on a machine of the same platform with no Python installed.
    ``fmi_version`` 3 builds the out-of-process FMU for FMI 3.0 co-simulation (the same
    worker, variables and behaviour; docs/fmu.md, FMI 2.0 and FMI 3.0).
    """
    from pse_taichi import Scenario

    _check_fmi_version(fmi_version)
    if fmi_version == 3 and in_process:
        raise ValueError("--in-process builds PythonFMU's FMI 2.0 FMU: not with --fmi-version 3")
    if not model_name.isidentifier():
        raise ValueError(f"model name {model_name!r} must be an identifier (it names the binary)")
    sc = Scenario.load(scenario_name_or_path).with_overrides(overrides)
    out_path = Path(out_path).resolve()
    if out_path.suffix != ".fmu":
        raise ValueError(f"{out_path}: the FMU file name must end in .fmu")
    if bundle and (in_process or python):
        raise ValueError("--bundle copies the interpreter running the build: not with --in-process or --python")
    interpreter = None if in_process or bundle else _interpreter(python)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="pse_fmu_") as tmp:
        stage = Path(tmp)
        (stage / "scenario.toml").write_text(sc.to_toml())
        (stage / "model_name.txt").write_text(model_name + "\n")
        sources = stage / "python"
        sources.mkdir()
        pkg = _package_sources(sources)
        digest = _tree_hash([SLAVE_TEMPLATE, *SLAVE_PARTS, pkg])
        (stage / "bundle_hash.txt").write_text(digest + "\n")
        # the slave as the FMU will run it, on the same resources (metadata for the XML)
        from . import slave as slave_mod

        inst = slave_mod.PSE(instance_name="build", resources=str(stage))
        if inst._failed:
            raise RuntimeError(f"the FMU's slave cannot be set up from {scenario_name_or_path}: {inst._failed}\n"
                               + getattr(inst, "setup_error", ""))
        descriptions = {"description": f"{slave_mod.PSE.description}; scenario: {sc.name}"}
        project_files = [stage / "scenario.toml", stage / "model_name.txt", stage / "bundle_hash.txt", sources]
        try:
            if bundle:
                exe = _bundle_env(stage)
                project_files.append(stage / BUNDLE_ENV)
                interpreter = str(exe.relative_to(stage))
            if not in_process:
                return _write_out_of_process(out_path, inst, model_name, SLAVE_TEMPLATE, "PSE", project_files,
                                             interpreter, descriptions, fmi_version, SLAVE_PARTS)
            module = f"pse_slave_{digest}"
            script_dir = stage / "script"
            script_dir.mkdir()
            script = script_dir / f"{module}.py"
            shutil.copy2(SLAVE_TEMPLATE, script)
            for part in SLAVE_PARTS:      # beside the script: resources/ of the FMU (slave._part)
                shutil.copy2(part, script_dir / part.name)
            fmu = _pythonfmu_build(script, out_path, project_files + [script_dir / p.name for p in SLAVE_PARTS])
            _postprocess(fmu, inst.variable_metadata(), inst.initial_unknowns(), descriptions)
        except BaseException:
            out_path.unlink(missing_ok=True)
            raise
    return fmu


def _check_fmi_version(fmi_version) -> None:
    if fmi_version not in FMI_VERSIONS:
        raise ValueError(f"FMI version {fmi_version!r}: must be 2 or 3")


def build_drive_fmu(out_path: str | Path = "ClimberDrive.fmu", python: str | None = None,
                    fmi_version: int = 2) -> Path:
    """Build the example climber-drive FMU (speed profile with limits; pure Python, out of
    process) for FMI 2.0 or 3.0 co-simulation."""
    _check_fmi_version(fmi_version)
    out_path = Path(out_path).resolve()
    out_path.parent.mkdir(parents=True, exist_ok=True)
    from . import drive_slave

    inst = drive_slave.ClimberDrive(instance_name="build")
    return _write_out_of_process(out_path, inst, "ClimberDrive", DRIVE_TEMPLATE, "ClimberDrive", [],
                                 _interpreter(python), None, fmi_version)


# ----------------------------------------------------------------- command line
def start_value(fmu: str | Path, name: str) -> str | None:
    """The start value (text) of the variable ``name`` in an FMU's modelDescription.xml (FMI 2.0 or 3.0)."""
    with zipfile.ZipFile(fmu) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    for v in root.find("ModelVariables"):
        if v.get("name") == name:
            if v.tag == "ScalarVariable":                 # FMI 2.0: the type element holds it
                return v[0].get("start")
            s = v.find("Start")                           # FMI 3.0: an attribute, a String's a child
            return s.get("value") if s is not None else v.get("start")
    return None
