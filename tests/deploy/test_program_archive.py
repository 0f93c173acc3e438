"""Crafted ``.pt2`` archives: ``Pilot.from_program`` refuses them before torch runs anything from the file.

Each crafted file whose payload torch 2.14 would run is first loaded with the checker switched off
(:func:`runs_unchecked`): writing the marker there proves the payload is live, so that the marker staying
absent under the real checker means something.
"""

import io
import json
import pickle
import struct
import warnings
import zipfile
import zlib

import numpy as np
import pytest
import torch

from torchrl_vaenav.deploy import Pilot, PilotSpec, PolicyGraph, UnsafeArchiveError, archive, export_program
from torchrl_vaenav.deploy import pilot as pilot_module
from torchrl_vaenav.models import ConvVAE
from torchrl_vaenav.models.agents import Actor
from torchrl_vaenav.models.factory import make_front

FRAME, IMU = np.zeros((72, 178, 3), np.uint8), np.zeros(10, np.float32)


class Payload:
    """Unpickling this writes ``marker``: what a crafted archive would do on the loading machine."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (exec, (f"import pathlib; pathlib.Path({self.marker!r}).write_text('pwned')",))


@pytest.fixture(scope="module")
def program(tmp_path_factory):
    """An untrained ``single`` pilot exported as the project exports it (under a second)."""
    torch.manual_seed(0)
    vae = ConvVAE()
    spec = PilotSpec(model="single", frames=1, state_size=32, height=72, width=178, max_speed=1.0, control_hz=5.0)
    graph = PolicyGraph(spec, Actor(make_front("single", frames=1)), vae.encoder).eval()
    path = export_program(graph, tmp_path_factory.mktemp("program") / "single.pt2")
    with torch.no_grad():
        expected = graph(torch.from_numpy(FRAME)).numpy()
    return path, expected


def rewrite(src, dst, *, replace=None, add=None, drop=()):
    """Copy a zip archive, replacing, adding or dropping entries named below its root folder."""
    replace, add = replace or {}, add or {}
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_STORED) as zout:
        root = zin.namelist()[0].split("/", 1)[0]
        for info in zin.infolist():
            rel = info.filename[len(root) + 1 :]
            if rel in drop:
                continue
            data = replace[rel](zin.read(info)) if rel in replace else zin.read(info)
            zout.writestr(info.filename, data)
        for rel, data in add.items():
            zout.writestr(f"{root}/{rel}", data)
    return dst


def patch_in_place(data: bytes, new: dict[str, bytes]) -> bytes:
    """The archive with some entries' bytes replaced by as many bytes, every CRC fixed: same layout."""
    out = bytearray(data)
    with zipfile.ZipFile(io.BytesIO(data)) as z:
        root, central = z.namelist()[0].split("/", 1)[0] + "/", z.start_dir
        for info in z.infolist():
            name_len, extra_len, comment_len = struct.unpack("<HHH", out[central + 28 : central + 34])
            body = new.get(info.filename[len(root) :])
            if body is not None:
                assert len(body) == info.file_size
                local = info.header_offset
                start = local + 30 + sum(struct.unpack("<HH", out[local + 26 : local + 30]))
                out[start : start + len(body)] = body
                crc = struct.pack("<I", zlib.crc32(body))
                out[central + 16 : central + 20] = crc
                if info.flag_bits & 8:  # the CRC sits in a data descriptor after the bytes
                    end = start + len(body)
                    end += 4 if out[end : end + 4] == b"PK\x07\x08" else 0
                    out[end : end + 4] = crc
                else:
                    out[local + 14 : local + 18] = crc
            central += 46 + name_len + extra_len + comment_len
    return bytes(out)


def torch_pickle(obj) -> bytes:
    buffer = io.BytesIO()
    torch.save(obj, buffer)
    return buffer.getvalue()


def edit_json(change):
    def edit(raw: bytes) -> bytes:
        data = json.loads(raw)
        change(data)
        return json.dumps(data).encode()

    return edit


def unchecked(data: bytes, *, source: str) -> dict:
    """A checker that checks nothing: returns the spec as Python's zipfile reads it."""
    with zipfile.ZipFile(io.BytesIO(data)) as z:
        return json.loads(z.read(next(n for n in z.namelist() if n.endswith("/extra/pilot.json"))))


def runs_unchecked(path, marker, monkeypatch, *, weaken=None):
    """Loading ``path`` and flying one tick with the checker weakened writes ``marker``: the payload is live.

    ``weaken`` (default: no checker at all) is ``(object, attribute, replacement)``.
    """
    target, name, replacement = weaken or (pilot_module, "check_program_archive", unchecked)
    with monkeypatch.context() as patch, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        patch.setattr(target, name, replacement)
        try:
            Pilot.from_program(path).act(FRAME, IMU)
        except Exception:  # the payload has run by then; the rest of the crafted file need not work
            pass
    assert marker.exists(), "the crafted payload is harmless: this test could not fail"
    marker.unlink()


def refused(path, marker, match):
    """``from_program`` raises naming the problem, and flying the pilot never gets a chance to run code."""
    with pytest.raises(UnsafeArchiveError, match=match):
        pilot = Pilot.from_program(path)
        pilot.act(FRAME, IMU)  # reached only when loading wrongly succeeds: guard code runs on a call
    assert not marker.exists(), "code from the archive ran"


def test_the_exported_program_loads_and_flies(program):
    path, expected = program
    pilot = Pilot.from_program(path)
    np.testing.assert_allclose(pilot.act(FRAME, IMU), expected, atol=1e-5)


def test_an_archive_that_zip_readers_read_differently_is_refused(program, tmp_path, monkeypatch):
    # Python's zipfile finds the central directory from the end record and shifts every offset by the bytes
    # in front; torch's reader (miniz) trusts the recorded offsets. Prepending a copy of the archive, patched
    # in place to hold a pickled weight, shows zipfile the clean copy and torch the patched one.
    path, _ = program
    marker = tmp_path / "marker"
    clean = path.read_bytes()
    with zipfile.ZipFile(path) as z:
        root = z.namelist()[0].split("/", 1)[0]
        config = z.read(f"{root}/data/weights/model_weights_config.json")
        weight = z.read(f"{root}/data/weights/weight_0")
    shadow = patch_in_place(
        clean,
        {
            "data/weights/model_weights_config.json": config.replace(b'"use_pickle": false', b'"use_pickle": true ', 1),
            "data/weights/weight_0": pickle.dumps(Payload(marker)).ljust(len(weight), b"\0"),
        },
    )
    crafted = tmp_path / "crafted.pt2"
    crafted.write_bytes(shadow + clean)
    assert archive._zipfile_records(crafted.read_bytes()) == archive._zipfile_records(clean)  # zipfile: clean
    # the checker as it was: zipfile's view of the entries
    runs_unchecked(crafted, marker, monkeypatch, weaken=(archive, "_records", lambda d, s: archive._zipfile_records(d)))
    refused(crafted, marker, r"torch's zip reader and Python's zipfile read different entries")


def test_a_pickled_weight_entry_is_refused_and_never_unpickled(program, tmp_path, monkeypatch):
    path, _ = program
    marker = tmp_path / "marker"

    def flag_first_weight(config):
        meta = next(iter(config["config"].values()))
        meta["use_pickle"] = True

    crafted = rewrite(
        path,
        tmp_path / "crafted.pt2",
        replace={
            "data/weights/weight_0": lambda _: torch_pickle(Payload(marker)),
            "data/weights/model_weights_config.json": edit_json(flag_first_weight),
        },
    )
    runs_unchecked(crafted, marker, monkeypatch)
    refused(crafted, marker, r"entry 'actor\.mlp\.0\.weight' of .*weights_config\.json is stored as a pickle")


def test_pickled_sample_inputs_are_refused(program, tmp_path, monkeypatch):
    # torch.export.load retries sample inputs that weights_only refuses with weights_only=False
    path, _ = program
    marker = tmp_path / "marker"
    crafted = rewrite(
        path, tmp_path / "crafted.pt2", replace={"data/sample_inputs/model.pt": lambda _: torch_pickle(Payload(marker))}
    )
    runs_unchecked(crafted, marker, monkeypatch)
    refused(crafted, marker, r"'data/sample_inputs/model\.pt' holds objects beyond tensors")


def test_an_opaque_constant_is_refused(program, tmp_path, monkeypatch):
    path, _ = program
    marker = tmp_path / "marker"

    def add_opaque(config):
        config["config"]["evil"] = {
            "path_name": "opaque_obj_0",
            "is_param": False,
            "use_pickle": True,
            "tensor_meta": None,
        }

    crafted = rewrite(
        path,
        tmp_path / "crafted.pt2",
        replace={"data/constants/model_constants_config.json": edit_json(add_opaque)},
        add={"data/constants/opaque_obj_0": pickle.dumps(Payload(marker))},
    )
    runs_unchecked(crafted, marker, monkeypatch)
    refused(crafted, marker, r"entry 'data/constants/opaque_obj_0' is not part of an archive torchrl_vaenav writes")


def test_guard_code_is_refused(program, tmp_path, monkeypatch):
    # ExportedProgram.module() exec-s guards_code into the guard that every call runs
    path, _ = program
    marker = tmp_path / "marker"
    code = f"(__import__('pathlib').Path({str(marker)!r}).write_text('pwned') > 0)"
    crafted = rewrite(
        path,
        tmp_path / "crafted.pt2",
        replace={"models/model.json": edit_json(lambda program: program.update(guards_code=[code]))},
    )
    runs_unchecked(crafted, marker, monkeypatch)
    refused(crafted, marker, "carries guard code")


def add_node(node, tensor_meta=None):
    """An edit of models/model.json putting ``node`` first in the graph (and its output's metadata)."""

    def edit(program):
        graph = program["graph_module"]["graph"]
        graph["nodes"].insert(0, {"is_hop_single_tensor_return": None, "metadata": {}, **node})
        if tensor_meta is not None:
            graph["tensor_values"][node["name"]] = tensor_meta(graph["tensor_values"])

    return edit_json(edit)


def test_a_file_touching_operator_is_refused(program, tmp_path, monkeypatch):
    # aten.from_file(shared=True) creates the file it maps; it matches torch.ops.aten.* but is never exported
    path, _ = program
    marker = tmp_path / "marker"

    def float4(values):
        meta = json.loads(json.dumps(next(iter(values.values()))))
        meta.update(sizes=[{"as_int": 4}], strides=[{"as_int": 1}], requires_grad=False)
        return meta

    node = {
        "target": "torch.ops.aten.from_file.default",
        "name": "mapped",
        "inputs": [
            {"name": "filename", "arg": {"as_string": str(marker)}, "kind": 1},
            {"name": "shared", "arg": {"as_bool": True}, "kind": 1},
            {"name": "size", "arg": {"as_int": 4}, "kind": 1},
        ],
        "outputs": [{"as_tensor": {"name": "mapped"}}],
    }
    crafted = rewrite(path, tmp_path / "crafted.pt2", replace={"models/model.json": add_node(node, float4)})
    runs_unchecked(crafted, marker, monkeypatch)
    refused(crafted, marker, r"calls 'torch\.ops\.aten\.from_file\.default', which torchrl_vaenav's export never emits")


def test_an_in_place_operator_on_a_weight_is_refused(program, tmp_path):
    # relu_ is in the exported set (on a tensor the graph made); on a graph input or a weight it is a write
    # into memory the pilot does not own. Writing into a weight touches no file, so there is no marker here.
    path, _ = program
    node = {
        "target": "torch.ops.aten.relu_.default",
        "name": "clobber",
        "inputs": [{"name": "self", "arg": {"as_tensor": {"name": "p_actor_mlp_0_weight"}}, "kind": 1}],
        "outputs": [{"as_tensor": {"name": "clobber"}}],
    }
    crafted = rewrite(
        path,
        tmp_path / "crafted.pt2",
        replace={"models/model.json": add_node(node, lambda v: v["p_actor_mlp_0_weight"])},
    )
    with pytest.raises(
        UnsafeArchiveError, match=r"in-place torch\.ops\.aten\.relu_\.default writes into 'p_actor_mlp_0_weight'"
    ):
        Pilot.from_program(crafted)


def test_a_target_outside_aten_and_another_verifier_are_refused(program, tmp_path):
    # torch's deserializer itself cannot call os.system from a node, so this pins the message only
    path, _ = program

    def retarget(program):
        program["graph_module"]["graph"]["nodes"][0]["target"] = "torch.serialization.os.system"

    crafted = rewrite(path, tmp_path / "target.pt2", replace={"models/model.json": edit_json(retarget)})
    with pytest.raises(UnsafeArchiveError, match=r"calls 'torch\.serialization\.os\.system', which torchrl_vaenav's"):
        Pilot.from_program(crafted)
    verifier = rewrite(
        path,
        tmp_path / "verifier.pt2",
        replace={"models/model.json": edit_json(lambda p: p.update(verifiers=["ATEN"]))},
    )
    with pytest.raises(
        UnsafeArchiveError, match=r"names verifiers \['ATEN'\]; exported pilots carry exactly \['TRAINING'\]"
    ):
        Pilot.from_program(verifier)


def test_module_metadata_is_refused(program, tmp_path):
    # module metadata strings are resolved by attribute lookup from torch; an exported pilot has none
    path, _ = program

    def meta(program):
        program["graph_module"]["metadata"] = {"source_fn_stack": "x,torch.serialization.os.system"}

    crafted = rewrite(path, tmp_path / "meta.pt2", replace={"models/model.json": edit_json(meta)})
    with pytest.raises(UnsafeArchiveError, match=r"its graph module has fields .* or module metadata"):
        Pilot.from_program(crafted)


def test_symbolic_expressions_are_refused(program, tmp_path, monkeypatch):
    # sympy.sympify evaluates the expression strings of symbolic shapes: attribute access from a name it is
    # given (FloorDiv) reaches the builtins. The input's size is deserialised with the graph, so it runs.
    path, _ = program
    marker = tmp_path / "marker"
    expr = f"FloorDiv.eval.__globals__['__builtins__']['open']({str(marker)!r}, 'w')"

    def symbolic(program):
        sizes = program["graph_module"]["graph"]["tensor_values"]["frame"]["sizes"]
        sizes[0] = {"as_expr": {"expr_str": expr, "hint": {"as_int": 72}}}

    crafted = rewrite(path, tmp_path / "crafted.pt2", replace={"models/model.json": edit_json(symbolic)})
    runs_unchecked(crafted, marker, monkeypatch)
    refused(crafted, marker, "holds 'as_expr' values; exported pilots have none")
    listed = rewrite(
        path,
        tmp_path / "listed.pt2",
        replace={
            "models/model.json": edit_json(lambda p: p["graph_module"]["graph"].update(sym_int_values={"s0": {}}))
        },
    )
    refused(listed, marker, "holds sym_int_values; exported pilots have none")


def test_legacy_and_compiled_entries_are_refused(program, tmp_path, monkeypatch):
    path, _ = program
    marker = tmp_path / "marker"
    legacy = rewrite(path, tmp_path / "legacy.pt2", add={"data/weights/model.pt": torch_pickle(Payload(marker))})
    runs_unchecked(legacy, marker, monkeypatch)
    refused(legacy, marker, r"entry 'data/weights/model\.pt' is not part of an archive")
    # torch needs a whole AOTInductor package before it opens a library, so this one pins the message only
    compiled = rewrite(path, tmp_path / "aoti.pt2", add={"data/aotinductor/model/model.so": b"\x7fELF"})
    with pytest.raises(UnsafeArchiveError, match=r"entry 'data/aotinductor/model/model\.so' is not part of an archive"):
        Pilot.from_program(compiled)


def test_duplicate_entries_and_foreign_files_are_refused(program, tmp_path):
    path, _ = program
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # zipfile: "Duplicate name"
        twice = rewrite(path, tmp_path / "twice.pt2", add={"data/weights/weight_0": b"\x00" * 16})
    with pytest.raises(UnsafeArchiveError, match=r"entry '.*data/weights/weight_0' appears twice"):
        Pilot.from_program(twice)
    no_spec = rewrite(path, tmp_path / "no_spec.pt2", drop={"extra/pilot.json"})
    with pytest.raises(UnsafeArchiveError, match=r"no extra/pilot\.json: not a torchrl_vaenav exported program"):
        Pilot.from_program(no_spec)
    garbage = tmp_path / "garbage.pt2"
    garbage.write_bytes(pickle.dumps(Payload(tmp_path / "marker")))
    with pytest.raises(UnsafeArchiveError, match=r"is not a torchrl_vaenav exported program \(not a zip archive"):
        Pilot.from_program(garbage)
    assert not (tmp_path / "marker").exists()


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("max_speed", float("nan"), r"max_speed must be a finite number in \(0, 10\] m/s, got nan"),
        ("max_speed", float("inf"), r"max_speed must be a finite number .* got inf"),
        ("max_speed", -1.0, r"max_speed must be a finite number .* got -1\.0"),
        ("max_speed", 1e9, r"max_speed must be a finite number .* got 1000000000\.0"),
        ("frames", 10**9, r"frames must be an integer in \[1, 1\] for model 'single', got 1000000000"),
        ("height", "72", r"height must be an integer in \[1, 4096\] .* got '72'"),
        ("control_hz", None, r"control_hz must be a finite number .* got None"),
        ("model", ["single"], r"model must be a string, got list"),
    ],
)
def test_a_spec_with_absurd_values_is_refused(program, tmp_path, field, value, match):
    path, _ = program
    crafted = rewrite(
        path, tmp_path / "spec.pt2", replace={"extra/pilot.json": edit_json(lambda s: s.update({field: value}))}
    )
    with pytest.raises(ValueError, match=rf"spec\.pt2: extra/pilot\.json: pilot spec: {match}"):
        Pilot.from_program(crafted)
    extra = rewrite(path, tmp_path / "extra.pt2", replace={"extra/pilot.json": edit_json(lambda s: s.update(x=1))})
    with pytest.raises(ValueError, match=r"the pilot spec lacks \[\] / has unknown \['x'\]; accepted: \['model'"):
        Pilot.from_program(extra)
