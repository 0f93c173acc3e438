"""The trained perception and policy outside TorchRL: one exportable graph, and the ``Pilot`` runtime."""

from torchrl_vaenav.deploy.archive import UnsafeArchiveError, check_program_archive
from torchrl_vaenav.deploy.graph import PilotSpec, PolicyGraph, policy_graph
from torchrl_vaenav.deploy.onnx_model import ONNX_OPERATORS, check_onnx_model
from torchrl_vaenav.deploy.pilot import Pilot, PilotOutputError, export_onnx, export_program

__all__ = [
    "ONNX_OPERATORS",
    "Pilot",
    "PilotOutputError",
    "PilotSpec",
    "PolicyGraph",
    "UnsafeArchiveError",
    "check_onnx_model",
    "check_program_archive",
    "export_onnx",
    "export_program",
    "policy_graph",
]
