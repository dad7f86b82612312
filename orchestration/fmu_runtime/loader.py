"""Loads an FMU's Python code for its binary (``fmi2.c``), isolated from the host's modules.

The FMU binary executes this file once per process (it carries it as a string) and calls
:func:`instantiate` from ``fmi2Instantiate``. That reads every file of the FMU's ``resources/``
into memory, keys the content by its SHA-256 and imports the slave script and the packages it
bundles from memory, under module names private to that content
(``_robocosim_fmu_<key>.plant_src.model`` ...):

* the host's ``sys.path`` and ``sys.modules`` play no part: a checkout of the same packages, another
  build of the FMU or a module of the same name that fails on import are never used, and the host's
  modules of those names are untouched afterwards;
* two builds with different content run side by side, each on its own code; instances of the same
  content share it (the code keeps no state between instances);
* after instantiation nothing is read from the unzip folder, so the host may delete it and unzip
  the FMU again for the next run.

Compiled modules (``resources/robocosim_compiled.json`` lists them, see
``orchestration/fmi/compiled.py``) are loaded from their files in the unzip folder (the dynamic
loader needs a file) in place of their ``.py``, each checked first: built for this Python, its
object intact and its source the ``.py`` beside it. If any check or import fails, or
``ROBOCOSIM_PURE_PYTHON`` is set, the whole bundle runs its plain Python and the instance logs one
line saying why.

Only the standard library is used here: this runs before any of the FMU's code.
"""

import hashlib
import importlib.machinery
import importlib.util
import json
import marshal
import os
import sys
import traceback
import types
from urllib.parse import unquote_to_bytes, urlparse

_PREFIX = "_robocosim_fmu_"
#: the manifest of the compiled modules, and the variable that forces the plain Python
MANIFEST_FILE = "robocosim_compiled.json"
PURE_PYTHON_ENV = "ROBOCOSIM_PURE_PYTHON"
#: how every line of an instance that runs its plain Python in spite of compiled modules ends
PLAIN_PYTHON = "running the plain Python"
#: compiled code by the SHA-256 of its source: a module that several FMUs carry (plant_src in both
#: paper FMUs, pythonfmu in every one) or that an FMU loaded again is compiled once per process
_CODE: dict[bytes, types.CodeType] = {}


def resource_path(uri):
    """Local folder of an FMI ``fmuResourceLocation`` (a ``file:`` URI, or a plain path).

    A URI's escapes are bytes of the path (``%FF`` is the byte 0xFF), decoded as the file system
    decodes names, so any folder name the host can create is found."""
    if uri.startswith("file:"):
        parsed = urlparse(uri)
        if parsed.netloc not in ("", "localhost"):
            raise ValueError(f"fmuResourceLocation {uri!r} is not on this machine")
        return os.fsdecode(unquote_to_bytes(parsed.path))
    return uri


def code_file():
    """The resources/ file of the bundle's code marshalled for this Python version."""
    return f"robocosim_code.{sys.implementation.cache_tag}.marshal"


def code_filename(name):
    """The file name a bundled module's code carries (its tracebacks' lines come from
    get_source)."""
    return f"<FMU resources>/{name}"


def marshal_code(files):
    """The content of :func:`code_file` for the bundle ``files`` {relative name: bytes}: every
    module's code with the SHA-256 of its source, behind this Python's magic number."""
    code = {
        n: (hashlib.sha256(b).digest(), compile(b, code_filename(n), "exec", dont_inherit=True))
        for n, b in sorted(files.items())
        if n.endswith(".py")
    }
    return importlib.util.MAGIC_NUMBER + marshal.dumps(code)


def _marshalled(files):
    """{relative name: (source SHA-256, code)} of the bundle's marshalled code; empty if it has
    none for this Python (the modules are then compiled from their sources)."""
    data = files.get(code_file())
    if not data or data[:4] != importlib.util.MAGIC_NUMBER:
        return {}
    try:
        return marshal.loads(data[4:])
    except (ValueError, EOFError, TypeError):
        return {}


def _read_bundle(root):
    """{relative posix path: bytes} of every file below ``root``, byte-code caches left out."""
    files = {}
    for folder, dirs, names in os.walk(root):
        dirs[:] = sorted(d for d in dirs if d != "__pycache__")
        for name in sorted(names):
            if name.endswith(".pyc"):
                continue
            path = os.path.join(folder, name)
            with open(path, "rb") as f:
                files[os.path.relpath(path, root).replace(os.sep, "/")] = f.read()
    return files


def _content_key(files):
    h = hashlib.sha256()
    for name in sorted(files):
        h.update(name.encode() + b"\0" + files[name] + b"\0")
    return h.hexdigest()[:24]


class _BundleImporter:
    """Meta-path finder and loader of the modules in one bundle, served from memory."""

    def __init__(self, files, root, extensions=None):
        self.files, self.root = files, root
        self.extensions = extensions or {}  # {module name: file of its compiled module}
        self.code = _marshalled(files)
        self.top = {n.split("/")[0][:-3] for n in files if "/" not in n and n.endswith(".py")}
        self.top |= {
            n.split("/")[0] for n in files if n.count("/") == 1 and n.endswith("/__init__.py")
        }

    def _source_name(self, fullname):
        base = fullname.replace(".", "/")
        if base + "/__init__.py" in self.files:
            return base + "/__init__.py", True
        if base + ".py" in self.files:
            return base + ".py", False
        return None, False

    def find_spec(self, fullname, path=None, target=None):
        if fullname.split(".")[0] not in self.top:
            return None
        if fullname in self.extensions:
            where = self.extensions[fullname]
            loader = importlib.machinery.ExtensionFileLoader(fullname, where)
            return importlib.machinery.ModuleSpec(fullname, loader, origin=where)
        name, package = self._source_name(fullname)
        if name is None:
            raise ModuleNotFoundError(
                f"No module named {fullname!r} in this FMU's resources", name=fullname
            )
        spec = importlib.machinery.ModuleSpec(
            fullname, self, is_package=package, origin=os.path.join(self.root, name)
        )
        spec.has_location = True
        if package:
            spec.submodule_search_locations = []  # submodules come from this finder only
        return spec

    def create_module(self, spec):
        return None

    def exec_module(self, module):
        name, _ = self._source_name(module.__name__)
        source = self.files[name]
        key = hashlib.sha256(source).digest()
        code = _CODE.get(key)
        if code is None:  # marshalled at build time for this source, else compiled now
            built = self.code.get(name)
            code = _CODE[key] = (
                built[1]
                if built is not None and built[0] == key
                else compile(source, code_filename(name), "exec", dont_inherit=True)
            )
        exec(code, module.__dict__)

    def get_source(self, fullname):  # for tracebacks once the unzip folder is gone
        name, _ = self._source_name(fullname)
        return None if name is None else self.files[name].decode("utf-8")


def _compiled_modules(files, root):
    """({module name: file} of the bundle's compiled modules, None) when all pass their checks;
    ({}, why not) when one fails or the plain Python is forced; ({}, None) for a plain bundle."""
    if MANIFEST_FILE not in files:
        return {}, None
    if os.environ.get(PURE_PYTHON_ENV, "") not in ("", "0"):
        return {}, f"{PURE_PYTHON_ENV} is set: {PLAIN_PYTHON}"
    try:
        manifest = json.loads(files[MANIFEST_FILE])
        python, modules = manifest["python"], manifest["modules"]
        entries = {
            n: (e["file"], e["object_sha256"], e["source_sha256"]) for n, e in modules.items()
        }
    except (ValueError, KeyError, TypeError, AttributeError):
        return {}, f"{MANIFEST_FILE} is unreadable: {PLAIN_PYTHON}"
    if python != importlib.machinery.EXTENSION_SUFFIXES[0]:
        return {}, (
            f"compiled modules built for {python}, not this Python "
            f"({importlib.machinery.EXTENSION_SUFFIXES[0]}): {PLAIN_PYTHON}"
        )
    found = {}
    for name, (file, object_sha256, source_sha256) in sorted(entries.items()):
        source = files.get(name.replace(".", "/") + ".py")
        obj = files.get(file)
        if obj is None or hashlib.sha256(obj).hexdigest() != object_sha256:
            return {}, f"compiled module {name} is missing or damaged: {PLAIN_PYTHON}"
        if source is None or hashlib.sha256(source).hexdigest() != source_sha256:
            return {}, f"compiled module {name} is stale (its source differs): {PLAIN_PYTHON}"
        found[name] = os.path.join(root, file)
    return found, None


def _import_private(files, root, script, key, extensions=None):
    """Import ``script`` and the bundled packages from ``files`` (the modules of ``extensions``
    compiled); return the script module."""
    if script not in _BundleImporter(files, root).top:
        raise ImportError(f"the FMU's resources have no slave script {script}.py")
    holder = import_private(files, root, [script], key, extensions)
    holder.slave_module = holder.modules[script]
    return holder.slave_module


def import_private(files, root, names, key, extensions=None):
    """Import the modules ``names`` of the bundle ``files`` (sources below ``root``; the modules of
    ``extensions`` from their compiled files) under names private to ``key``; the host's modules of
    the same names are untouched. Returns the holder module ``_robocosim_fmu_<key>``, whose
    ``modules`` maps each bundled module's plain name to the module."""
    importer = _BundleImporter(files, root, extensions)
    private = _PREFIX + key

    def bundled(name):
        return name.split(".")[0] in importer.top

    import _imp

    _imp.acquire_lock()
    try:
        saved = {n: sys.modules.pop(n) for n in list(sys.modules) if bundled(n)}
        sys.meta_path.insert(0, importer)
        try:
            for name in names:
                __import__(name)
        finally:
            sys.meta_path.remove(importer)
            loaded = {n: sys.modules.pop(n) for n in list(sys.modules) if bundled(n)}
            sys.modules.update(saved)
        for n, m in loaded.items():
            sys.modules[f"{private}.{n}"] = m
        holder = types.ModuleType(private, "modules of one FMU content, loaded from memory")
        holder.modules = loaded
        sys.modules[private] = holder
    finally:
        _imp.release_lock()
    return holder


def _load(files, root, script, key, extensions, note):
    """(slave module, note or None, private key): the compiled bundle (key suffix ``c``) when
    ``extensions`` load, else the plain one (``p``); each imported once per process."""
    if extensions:
        holder = sys.modules.get(_PREFIX + key + "c")
        if holder is not None:
            return holder.slave_module, None, key + "c"
        try:
            return _import_private(files, root, script, key + "c", extensions), None, key + "c"
        except Exception as exc:  # noqa: BLE001 - any failure of a compiled module: plain Python
            note = f"compiled modules failed to load ({exc}): {PLAIN_PYTHON}"
    holder = sys.modules.get(_PREFIX + key + "p")
    module = holder.slave_module if holder is not None else None
    if module is None:
        module = _import_private(files, root, script, key + "p")
    return module, note, key + "p"


def _slave_class(module, model_identifier):
    """The Fmi2Slave subclass of the script: the one named like the model, else the only one."""
    cls = getattr(module, model_identifier, None)
    if isinstance(cls, type):
        return cls
    found = [
        v
        for v in vars(module).values()
        if isinstance(v, type) and v.__module__ == module.__name__ and hasattr(v, "do_step")
    ]
    if len(found) != 1:
        raise ImportError(
            f"the slave script defines no class {model_identifier!r} "
            f"(found {[c.__name__ for c in found] or 'none'})"
        )
    return found[0]


def instantiate(resource_uri, instance_name, model_identifier, visible):
    """A callable that makes a new slave instance (called again by fmi2Reset)."""
    root = resource_path(resource_uri)
    if not os.path.isdir(root):
        raise FileNotFoundError(f"fmuResourceLocation {resource_uri!r}: no folder {root!r}")
    files = _read_bundle(root)
    script_file = files.get("slavemodule.txt", b"").decode().strip() or model_identifier
    key = _content_key(files)
    extensions, note = _compiled_modules(files, root)
    module, note, key = _load(files, root, script_file, key, extensions, note)
    cls = _slave_class(module, model_identifier)
    if note is not None:
        warning = sys.modules[f"{_PREFIX}{key}.pythonfmu.enums"].Fmi2Status.warning

    def make():
        slave = cls(instance_name=instance_name, resources=root, visible=bool(visible))
        if note is not None:
            slave.log(note, warning)
        return slave

    return make


def describe(exc_type, exc, tb):
    """The traceback text of an exception raised into the binary."""
    return "".join(traceback.format_exception(exc_type, exc, tb)).rstrip()
