"""Checking an ONNX pilot before onnxruntime sees it.

onnxruntime reads what a model file points at: a tensor whose data lives in an external file is read from
that file (a path the model names, relative to the model's folder, or absolute), and a node of a custom
domain or a model-local function can call code beyond the standard operators. :func:`check_onnx_model`
accepts exactly what :func:`~torchrl_vaenav.deploy.export_onnx` writes for a
:class:`~torchrl_vaenav.deploy.graph.PolicyGraph`: one self-contained graph of :data:`ONNX_OPERATORS` in
the default domain, every tensor stored inside the file, and refuses anything else, naming it, before a
session is made. The session is then made from the checked bytes, with no path, so that nothing is read
beside the file.
"""

from __future__ import annotations

from torchrl_vaenav.deploy.archive import UnsafeArchiveError

# Every operator that torch.onnx.export (dynamo) emits for single, continuous, stm and mobilenet, all in the
# default ONNX domain (tests/deploy checks that exporting the four models gives exactly this set).
ONNX_OPERATORS = frozenset(
    {
        "Add",
        "Cast",
        "Clip",
        "Concat",
        "Conv",
        "Div",
        "Expand",
        "Gather",
        "Gemm",
        "LSTM",
        "ReduceMean",
        "Relu",
        "Reshape",
        "Slice",
        "Sub",
        "Tanh",
        "Transpose",
        "Unsqueeze",
        "Where",
    }
)


def check_onnx_model(data: bytes, *, meta_key: str, source: str = "model") -> tuple[bytes, str]:
    """Check the bytes of an ONNX model; return ``(bytes to give onnxruntime, the metadata under meta_key)``.

    The returned bytes are the checked model re-serialised without unknown fields, so that onnxruntime
    reads exactly what was checked.

    Raises:
        UnsafeArchiveError: not an ONNX model; external data (any tensor whose bytes live in another file);
            a custom domain, a model-local function, a subgraph, training information, or an operator
            outside :data:`ONNX_OPERATORS`; or no ``meta_key`` metadata.
    """
    import onnx
    from google.protobuf.message import DecodeError

    try:
        model = onnx.ModelProto.FromString(data)
    except (DecodeError, ValueError, RuntimeError) as err:
        raise UnsafeArchiveError(f"{source} is not a loadable ONNX model: {err}") from None
    model.DiscardUnknownFields()
    if not model.HasField("graph") or not model.graph.node:
        raise UnsafeArchiveError(f"{source} is not a loadable ONNX model (no graph)")
    domains = {opset.domain for opset in model.opset_import}
    if domains - {"", "ai.onnx"}:
        raise UnsafeArchiveError(
            f"{source}: operator domains {sorted(domains)}; exported pilots use only the default ONNX domain"
        )
    if model.functions or model.training_info:
        raise UnsafeArchiveError(
            f"{source} holds model-local functions or training information; exported pilots have none"
        )
    graph = model.graph
    for tensor in (*graph.initializer, *(t for s in graph.sparse_initializer for t in (s.values, s.indices))):
        _check_stored_inside(tensor, source)
    for node in graph.node:
        if node.domain not in ("", "ai.onnx") or node.op_type not in ONNX_OPERATORS:
            raise UnsafeArchiveError(
                f"{source}: node {node.name!r} runs {node.domain or 'ai.onnx'}::{node.op_type}, which torchrl_vaenav's "
                f"export never emits; accepted: {sorted(ONNX_OPERATORS)}"
            )
        for attribute in node.attribute:
            if attribute.type in (onnx.AttributeProto.GRAPH, onnx.AttributeProto.GRAPHS):
                raise UnsafeArchiveError(f"{source}: node {node.name!r} holds a subgraph; exported pilots have none")
            tensors = [*attribute.tensors, attribute.t] if attribute.HasField("t") else attribute.tensors
            for tensor in tensors:
                _check_stored_inside(tensor, source)
    meta = {entry.key: entry.value for entry in model.metadata_props}
    if meta_key not in meta:
        raise UnsafeArchiveError(f"{source} has no {meta_key!r} metadata: not exported by torchrl_vaenav")
    return model.SerializeToString(), meta[meta_key]


def _check_stored_inside(tensor, source: str) -> None:
    import onnx

    if tensor.data_location == onnx.TensorProto.EXTERNAL or tensor.external_data:
        location = {entry.key: entry.value for entry in tensor.external_data}.get("location")
        raise UnsafeArchiveError(
            f"{source}: tensor {tensor.name!r} keeps its data in another file ({location!r}); exported pilots "
            "store every tensor inside the .onnx file, and external data is never read"
        )
