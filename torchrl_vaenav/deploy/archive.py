"""Checking a ``torch.export`` archive (``.pt2``) before ``torch.export.load`` sees it.

``torch.export.load`` runs code from the archive in several places: weight and constant entries flagged
``use_pickle`` go through ``torch.load(weights_only=False)`` or ``pickle.loads``; custom-object entries
through the TorchScript unpickler; sample inputs that ``weights_only`` refuses are retried with
``weights_only=False``; ``guards_code`` strings are ``exec``-ed into a guard function; symbolic
expressions (``expr_str``) are parsed by ``sympy.sympify``, which evaluates them; a node's target may
name any callable reachable from ``torch``, and ATen itself has operators that open, create and map files
(``aten.from_file``) and in-place operators that write through such a mapping; AOTInductor entries are
compiled native code.

:func:`check_program_archive` accepts exactly what :func:`~torchrl_vaenav.deploy.export_program` writes
for a :class:`~torchrl_vaenav.deploy.graph.PolicyGraph` and refuses everything else, naming the entry,
before any of it is deserialised:

- the entries are read with torch's own zip reader (``torch._C.PyTorchFileReader``, what
  ``torch.export.load`` uses), and Python's ``zipfile`` must read the very same entries and bytes: a file
  that two zip readers see differently (a central directory that one reader finds by the end record and
  the other by the recorded offset) is refused;
- every node calls one of :data:`OPERATORS`, the exact set of ATen overloads that exporting the four
  models emits (no pattern); an in-place one only on a tensor an earlier node made;
- the verifier is :data:`VERIFIERS`, the schema is this torch's, weights are raw bytes, and the graph has
  static shapes, no guard code, no subgraphs, no custom objects and no mutated inputs.
"""

from __future__ import annotations

import io
import json
import re
import zipfile

import torch
from torch._export.serde.schema import SCHEMA_VERSION

# What torch.export.save writes for a graph of ATen operators with raw-byte weights, below the root folder.
FIXED_ENTRIES = frozenset(
    {
        "archive_format",
        "archive_version",
        "byteorder",
        ".data/version",
        ".data/serialization_id",
        "models/model.json",
        "data/weights/model_weights_config.json",
        "data/constants/model_constants_config.json",
        "data/sample_inputs/model.pt",
        "extra/pilot.json",
    }
)
REQUIRED_ENTRIES = ("archive_format", "models/model.json", "data/weights/model_weights_config.json", "extra/pilot.json")
PAYLOADS = {  # payload config -> (folder, file name pattern)
    "data/weights/model_weights_config.json": ("data/weights/", re.compile(r"weight_[0-9]+")),
    "data/constants/model_constants_config.json": ("data/constants/", re.compile(r"tensor_[0-9]+")),
}
PAYLOAD_FILE = re.compile(r"data/weights/weight_[0-9]+|data/constants/tensor_[0-9]+")
# Every operator that torch.export emits for single, continuous, stm and mobilenet (tests/deploy checks that
# exporting the four models gives exactly this set). In-place ones are marked by their trailing underscore.
OPERATORS = frozenset(
    f"torch.ops.aten.{name}"
    for name in (
        "_assert_tensor_metadata.default",
        "adaptive_avg_pool2d.default",
        "add.Tensor",
        "batch_norm.default",
        "cat.default",
        "conv2d.default",
        "div.Tensor",
        "div_.Tensor",
        "dropout.default",
        "expand_as.default",
        "flatten.using_ints",
        "hardtanh_.default",
        "linear.default",
        "lstm.input",
        "permute.default",
        "relu.default",
        "relu_.default",
        "reshape.default",
        "select.int",
        "slice.Tensor",
        "sub.Tensor",
        "tanh.default",
        "to.dtype",
        "unsqueeze.default",
        "where.self",
        "zeros.default",
    )
)
VERIFIERS = ["TRAINING"]  # the dialect torch.export.export (non-strict, for training) stamps
PROGRAM_KEYS = frozenset(
    {
        "graph_module",
        "opset_version",
        "range_constraints",
        "schema_version",
        "verifiers",
        "torch_version",
        "guards_code",
    }
)
NODE_METADATA = frozenset({"stack_trace", "nn_module_stack", "torch_fn"})  # plain strings, never resolved
INPUT_KINDS = frozenset({"user_input", "parameter", "buffer", "tensor_constant"})
OUTPUT_KINDS = frozenset({"user_output"})  # no mutation of inputs, buffers or parameters
# JSON keys of what a static ATen graph never holds: symbolic expressions (sympify), custom objects, subgraphs
# (as_operator: a reference to a callable, resolved by attribute lookup from torch)
FORBIDDEN_KEYS = (
    "as_expr",
    "expr_str",
    "as_custom_obj",
    "as_graph",
    "as_operator",
    "as_sym_int",
    "as_sym_float",
    "as_sym_bool",
)
GRAPH_MODULE_KEYS = frozenset({"graph", "signature", "module_call_graph", "metadata", "treespec_namedtuple_fields"})


class UnsafeArchiveError(ValueError):
    """A ``.pt2`` archive holds something :func:`check_program_archive` does not load."""


def check_program_archive(data: bytes, *, source: str = "archive") -> dict:
    """Check the bytes of a ``.pt2`` archive; return the parsed ``extra/pilot.json`` (a dict, not yet validated).

    Raises:
        UnsafeArchiveError: a file that torch's zip reader cannot read or that Python's ``zipfile`` reads
            differently; a pickled or opaque entry (``use_pickle``, custom or opaque objects, legacy pickled
            weight files, sample inputs that ``torch.load(weights_only=True)`` refuses), compiled code, guard
            code, symbolic expressions, a node target outside :data:`OPERATORS`, an in-place operator on an
            input or weight, another verifier or schema, or any entry torchrl_vaenav does not write.
    """
    records = _records(data, source)

    def read_json(name: str):
        try:
            return json.loads(records[name])
        except (UnicodeDecodeError, json.JSONDecodeError) as err:
            raise UnsafeArchiveError(f"{source}: entry {name!r} is not JSON: {err}") from None

    if records["archive_format"] != b"pt2":
        raise UnsafeArchiveError(f"{source}: archive_format is not 'pt2'")
    for config_name, (folder, pattern) in PAYLOADS.items():
        if config_name in records:
            _check_payload_config(read_json(config_name), config_name, folder, pattern, records, source)
    if "data/sample_inputs/model.pt" in records:  # torch retries these with weights_only=False on failure
        try:
            torch.load(io.BytesIO(records["data/sample_inputs/model.pt"]), weights_only=True)
        except Exception as err:
            raise UnsafeArchiveError(
                f"{source}: entry 'data/sample_inputs/model.pt' holds objects beyond tensors and plain data "
                f"(refused: torch would unpickle it with weights_only=False): {str(err).splitlines()[0]}"
            ) from None
    _check_program(read_json("models/model.json"), source)
    spec = read_json("extra/pilot.json")
    if not isinstance(spec, dict):
        raise UnsafeArchiveError(f"{source}: extra/pilot.json is not a JSON object")
    return spec


def _records(data: bytes, source: str) -> dict[str, bytes]:
    """``{name below the root folder: bytes}`` as torch's reader gives them, after checking that Python's
    ``zipfile`` gives the same; every entry unique and known."""
    try:
        reader = torch._C.PyTorchFileReader(io.BytesIO(data))
        names = reader.get_all_records()
    except Exception as err:
        line = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise UnsafeArchiveError(
            f"{source} is not a torchrl_vaenav exported program (not a zip archive: {line})"
        ) from None
    seen = set()
    for name in names:
        if name.lower() in seen:  # torch's zip reader matches names without regard to case
            raise UnsafeArchiveError(f"{source}: entry {name!r} appears twice")
        seen.add(name.lower())
        if name not in FIXED_ENTRIES and not PAYLOAD_FILE.fullmatch(name):
            raise UnsafeArchiveError(
                f"{source}: entry {name!r} is not part of an archive torchrl_vaenav writes (pickled, custom or "
                "opaque objects, legacy weight files and compiled code are refused)"
            )
    missing = [name for name in REQUIRED_ENTRIES if name not in names]
    if missing:
        raise UnsafeArchiveError(f"{source}: no {', '.join(missing)}: not a torchrl_vaenav exported program")
    try:
        records = {name: reader.get_record(name) for name in names}
    except Exception as err:  # a damaged member (bad CRC, truncated data)
        raise UnsafeArchiveError(f"{source}: an entry cannot be read: {str(err).strip().splitlines()[0]}") from None
    if _zipfile_records(data) != records:
        raise UnsafeArchiveError(
            f"{source}: torch's zip reader and Python's zipfile read different entries from this file (a "
            "crafted zip layout); only archives that every zip reader reads alike are loaded"
        )
    return records


def _zipfile_records(data: bytes) -> dict[str, bytes] | None:
    """The same view through Python's ``zipfile`` (``None`` where it cannot read the file or finds entries
    outside one root folder, twice, or hidden from torch's listing)."""
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as archive:
            infos = archive.infolist()
            root = infos[0].filename.split("/", 1)[0] + "/" if infos else ""
            records = {}
            for info in infos:
                if not info.filename.startswith(root) or info.is_dir() or info.filename[len(root) :] in records:
                    return None
                records[info.filename[len(root) :]] = archive.read(info)
            return records
    except Exception:
        return None


def _check_payload_config(config, name: str, folder: str, pattern, records, source: str) -> None:
    items = config.get("config") if isinstance(config, dict) else None
    if not isinstance(items, dict):
        raise UnsafeArchiveError(f"{source}: {name} does not hold a payload config")
    for fqn, meta in items.items():
        if not isinstance(meta, dict) or meta.get("use_pickle") is not False:
            raise UnsafeArchiveError(
                f"{source}: entry {fqn!r} of {name} is stored as a pickle (use_pickle); only raw tensor bytes load"
            )
        path = meta.get("path_name")
        if not isinstance(path, str) or not pattern.fullmatch(path) or folder + path not in records:
            raise UnsafeArchiveError(f"{source}: entry {fqn!r} of {name} points at {path!r}, not a raw tensor file")
        if not isinstance(meta.get("tensor_meta"), dict):
            raise UnsafeArchiveError(f"{source}: entry {fqn!r} of {name} has no tensor metadata")


def _check_program(program, source: str) -> None:
    where = f"{source}: models/model.json"
    if not isinstance(program, dict) or not isinstance(program.get("graph_module"), dict):
        raise UnsafeArchiveError(f"{where} is not a serialised ExportedProgram")
    unknown = sorted(set(program) - PROGRAM_KEYS)
    if unknown:
        raise UnsafeArchiveError(f"{where} has fields {unknown}; an exported pilot has only {sorted(PROGRAM_KEYS)}")
    if program.get("verifiers") != VERIFIERS:
        raise UnsafeArchiveError(
            f"{where} names verifiers {program.get('verifiers')!r}; exported pilots carry exactly {VERIFIERS}"
        )
    version = program.get("schema_version")
    if not isinstance(version, dict) or version.get("major") != SCHEMA_VERSION[0]:
        raise UnsafeArchiveError(f"{where} has schema version {version!r}; this torch reads major {SCHEMA_VERSION[0]}")
    opsets = program.get("opset_version")
    if not isinstance(opsets, dict) or set(opsets) != {"aten"}:
        raise UnsafeArchiveError(f"{where} names operator sets {opsets!r}; exported pilots use only 'aten'")
    if program.get("guards_code"):  # exec-ed by ExportedProgram.module()
        raise UnsafeArchiveError(f"{where} carries guard code; a static graph has none")
    if program.get("range_constraints"):
        raise UnsafeArchiveError(f"{where} has symbolic shapes; exported pilots are static")
    module = program["graph_module"]
    if not set(module) <= GRAPH_MODULE_KEYS or module.get("metadata") or module.get("treespec_namedtuple_fields"):
        raise UnsafeArchiveError(
            f"{where}: its graph module has fields {sorted(module)} or module metadata; exported pilots have only "
            f"{sorted(GRAPH_MODULE_KEYS)}, with no metadata"
        )
    graph = module.get("graph")
    if not isinstance(graph, dict) or not isinstance(graph.get("nodes"), list):
        raise UnsafeArchiveError(f"{where} has no graph")
    for key in ("sym_int_values", "sym_bool_values", "sym_float_values", "custom_obj_values"):
        if graph.get(key):
            raise UnsafeArchiveError(f"{where} holds {key}; exported pilots have none")
    _check_signature(program["graph_module"].get("signature"), where)
    _check_nodes(graph["nodes"], where)
    key = _find_key(program, FORBIDDEN_KEYS)
    if key is not None:
        raise UnsafeArchiveError(f"{where} holds {key!r} values; exported pilots have none")


def _check_signature(signature, where: str) -> None:
    specs = signature if isinstance(signature, dict) else {}
    for field, accepted in (("input_specs", INPUT_KINDS), ("output_specs", OUTPUT_KINDS)):
        items = specs.get(field)
        if not isinstance(items, list):
            raise UnsafeArchiveError(f"{where} has no graph signature ({field})")
        for item in items:
            kinds = set(item) if isinstance(item, dict) else {repr(item)}
            if len(kinds) != 1 or not kinds <= accepted:
                raise UnsafeArchiveError(
                    f"{where} has a {field[:-6]} of kind {sorted(kinds)}; exported pilots have only {sorted(accepted)}"
                )


def _check_nodes(nodes: list, where: str) -> None:
    made = set()  # tensors an earlier node produced: the only ones an in-place operator may write
    for node in nodes:
        target = node.get("target") if isinstance(node, dict) else None
        if not isinstance(target, str) or target not in OPERATORS:
            raise UnsafeArchiveError(
                f"{where} calls {target!r}, which torchrl_vaenav's export never emits; accepted: the "
                f"{len(OPERATORS)} ATen operators of deploy.archive.OPERATORS"
            )
        metadata = node.get("metadata") or {}
        if not isinstance(metadata, dict) or not set(metadata) <= NODE_METADATA:
            raise UnsafeArchiveError(
                f"{where}: node {node.get('name')!r} has metadata {sorted(metadata)}; accepted: {sorted(NODE_METADATA)}"
            )
        inputs = node.get("inputs")
        if not isinstance(inputs, list):
            raise UnsafeArchiveError(f"{where}: node {node.get('name')!r} has no input list")
        if target.split(".")[-2].endswith("_"):  # aten.<name>_.<overload>: writes into its first argument
            first = inputs[0].get("arg", {}).get("as_tensor", {}) if inputs and isinstance(inputs[0], dict) else {}
            name = first.get("name") if isinstance(first, dict) else None
            if name not in made:
                raise UnsafeArchiveError(
                    f"{where}: in-place {target} writes into {name!r}, which is not a tensor an earlier node made "
                    "(graph inputs, weights and constants are never written)"
                )
        for output in node.get("outputs") or []:
            tensor = output.get("as_tensor") if isinstance(output, dict) else None
            if isinstance(tensor, dict) and isinstance(tensor.get("name"), str):
                made.add(tensor["name"])
            elif isinstance(output, dict) and isinstance(output.get("as_tensors"), list):
                made.update(t.get("name") for t in output["as_tensors"] if isinstance(t, dict))


def _find_key(value, keys: tuple[str, ...]) -> str | None:
    stack = [value]
    while stack:
        item = stack.pop()
        if isinstance(item, dict):
            for k, v in item.items():
                if k in keys:
                    return k
                stack.append(v)
        elif isinstance(item, list):
            stack.extend(item)
    return None
