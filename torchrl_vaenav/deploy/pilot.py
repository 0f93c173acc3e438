"""Export the trained perception and policy, and fly it: the :class:`Pilot` runtime.

    from torchrl_vaenav.deploy import Pilot, export_onnx
    export_onnx("runs/stm/best.pt", "stm.onnx")
    pilot = Pilot.from_onnx("stm.onnx")                  # onnxruntime; or Pilot.from_checkpoint("runs/stm/best.pt")
    pilot.reset()                                        # at every flight's start
    vy, vz = pilot(frame, imu)                           # frame [72, 178, 3] uint8, imu [10] -> m/s

The spec of the graph (model, frame stack, image size, max speed, control rate) travels inside the exported
file: as ONNX metadata (``torchrl_vaenav.pilot``) and as an extra file of the ``torch.export`` archive.
"""

from __future__ import annotations

import contextlib
import io
import json
import warnings
from pathlib import Path

import numpy as np
import torch

from torchrl_vaenav.checkpoint import atomic_write
from torchrl_vaenav.deploy.archive import UnsafeArchiveError, check_program_archive
from torchrl_vaenav.deploy.graph import IMU_SIZE, PilotSpec, PolicyGraph, policy_graph
from torchrl_vaenav.deploy.onnx_model import check_onnx_model

META_KEY = "torchrl_vaenav.pilot"


class PilotOutputError(ValueError):
    """The graph returned a command that is not finite or not in [-1, 1]: the tick is refused, not clipped."""


def _graph(source) -> PolicyGraph:
    if isinstance(source, PolicyGraph):
        return source.eval()
    from torchrl_vaenav.agent_io import load_agent

    return policy_graph(load_agent(source))


def export_onnx(source, path: str | Path) -> Path:
    """Export a checkpoint (path) or a :class:`PolicyGraph` to ONNX (``torch.onnx.export``, dynamo)."""
    import onnx

    graph = _graph(source)
    spec = graph.spec
    with torch.no_grad(), contextlib.redirect_stdout(io.StringIO()):  # the exporter narrates on stdout
        program = torch.onnx.export(
            graph,
            graph.example_inputs(),
            input_names=spec.input_names(),
            output_names=spec.output_names(),
            dynamo=True,
            verbose=False,
        )
    proto = program.model_proto
    entry = proto.metadata_props.add()
    entry.key, entry.value = META_KEY, json.dumps(spec.to_dict())
    return atomic_write(path, lambda tmp: onnx.save(proto, tmp))


def export_program(source, path: str | Path) -> Path:
    """Export a checkpoint (path) or a :class:`PolicyGraph` with ``torch.export`` to a ``.pt2`` archive."""
    graph = _graph(source)
    with torch.no_grad():
        program = torch.export.export(graph, graph.example_inputs())
    extra = {"pilot.json": json.dumps(graph.spec.to_dict())}
    with warnings.catch_warnings():  # "no complete tensor found": the weights are on the CPU
        warnings.simplefilter("ignore", UserWarning)
        return atomic_write(path, lambda tmp: torch.export.save(program, tmp, extra_files=extra))


class Pilot:
    """Per control tick: an RGB frame and the 10 IMU values in, ``(vy, vz)`` in m/s out.

    The pilot keeps the frame history of the stacked models itself; call :meth:`reset` at a flight's
    start. Build one with :meth:`from_checkpoint` (torch; the loader for files from anywhere: weights and a
    validated configuration, the graph built from this package's code), :meth:`from_onnx` (onnxruntime) or
    :meth:`from_program` (a ``torch.export`` archive); the last two accept only exactly what
    :func:`export_onnx` / :func:`export_program` write.

    Raises:
        ValueError: from :meth:`act` and ``__call__``, for a frame that is not ``uint8 [H, W, 3]`` of the
            graph's size or IMU values that are not 10 finite numbers.
        PilotOutputError: from :meth:`act` and ``__call__``, when the graph returns an action that is not 2
            finite values in [-1, 1] (or a history of the wrong shape or not finite). Nothing is clipped:
            the tick is refused, the history is left as it was, and the caller's fallback (hover, stop)
            decides what the UAV does.
    """

    def __init__(self, spec: PilotSpec, run, backend: str) -> None:
        self.spec = spec
        self.backend = backend
        self._run = run  # (frame, imu, history, first) numpy -> (action, history) numpy
        self.reset()

    # ------------------------------------------------------------------------------ builders
    @classmethod
    def from_checkpoint(cls, path: str | Path) -> Pilot:
        """Fly a training checkpoint (``latest.pt``, ``best.pt``) or the smaller file of
        :func:`~torchrl_vaenav.agent_io.save_agent`.

        The safe loader for a file from an untrusted source: it is read with ``torch.load(weights_only=True)``
        and its digest checked, its configuration validated, and the graph is this package's own code with
        the file's weights loaded into it; nothing from the file is run.

        Raises:
            CheckpointError: missing, corrupt or foreign files, an invalid configuration, or weights that do
                not fit the model.
        """
        graph = _graph(path)
        return cls(graph.spec, _torch_runner(graph), "torch")

    @classmethod
    def from_program(cls, path: str | Path) -> Pilot:
        """Load a ``.pt2`` written by :func:`export_program`.

        The archive is read once and checked by :func:`~torchrl_vaenav.deploy.archive.check_program_archive`
        before ``torch.export.load`` sees those same bytes, through the zip reader torch uses: anything that is
        not exactly what :func:`export_program` writes (another operator, another reader's view of the zip,
        pickled or opaque entries, guard code, symbolic expressions) is refused, and so is a spec with a
        field out of range (``ValueError``); loading runs no code from the file.
        """
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no exported program")
        data = path.read_bytes()  # checked and loaded from memory: the file cannot change in between
        fields = check_program_archive(data, source=str(path))
        spec = PilotSpec.from_dict(fields, source=f"{path}: extra/pilot.json")
        extra = {"pilot.json": ""}
        try:
            with warnings.catch_warnings():  # "no complete tensor found": the weights are on the CPU
                warnings.simplefilter("ignore", UserWarning)
                module = torch.export.load(io.BytesIO(data), extra_files=extra).module()
        except Exception as err:  # a foreign or damaged archive
            raise ValueError(f"{path} is not a torchrl_vaenav exported program: {err}") from None
        return cls(spec, _torch_runner(module, spec), "torch.export")

    @classmethod
    def from_onnx(cls, path: str | Path, *, threads: int = 1) -> Pilot:
        """Load a ``.onnx`` written by :func:`export_onnx` into onnxruntime.

        The file is read once and checked by :func:`~torchrl_vaenav.deploy.onnx_model.check_onnx_model`:
        external data, custom domains, functions, subgraphs and operators that :func:`export_onnx` never
        emits are refused (``ValueError``), and so is a spec with a field out of range; the session is made
        from the checked bytes, so onnxruntime reads no other file.
        """
        import onnxruntime as ort

        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no ONNX model")
        model, meta = check_onnx_model(path.read_bytes(), meta_key=META_KEY, source=str(path))
        try:
            fields = json.loads(meta)
        except json.JSONDecodeError as err:
            raise UnsafeArchiveError(f"{path}: its {META_KEY!r} metadata is not JSON: {err}") from None
        spec = PilotSpec.from_dict(fields, source=f"{path}: {META_KEY} metadata")
        options = ort.SessionOptions()
        options.intra_op_num_threads = threads
        options.inter_op_num_threads = 1
        try:
            session = ort.InferenceSession(model, options, providers=["CPUExecutionProvider"])
        except Exception as err:
            raise ValueError(f"{path} is not a loadable ONNX model: {str(err).strip().splitlines()[0]}") from None
        names = spec.input_names()

        def run(frame, imu, history, first):
            values = {"frame": frame, "imu": imu, "history": history, "first": np.array(first)}
            out = session.run(None, {n: values[n] for n in names})
            return out[0], (out[1] if spec.stacked else None)

        return cls(spec, run, "onnxruntime")

    # ------------------------------------------------------------------------------ ticks
    def reset(self) -> None:
        """Forget the history: the next tick starts a flight (its state fills the whole stack)."""
        s = self.spec
        self._history = np.zeros((max(s.frames - 1, 1), max(s.state_size, 1)), dtype=np.float32)
        self._first = True

    def _check(self, frame, imu) -> tuple[np.ndarray, np.ndarray]:
        s = self.spec
        if not isinstance(frame, np.ndarray) or frame.dtype != np.uint8 or frame.shape != (s.height, s.width, 3):
            got = f"{frame.dtype} {list(frame.shape)}" if isinstance(frame, np.ndarray) else type(frame).__name__
            raise ValueError(f"frame must be a uint8 array [{s.height}, {s.width}, 3] (H x W x RGB), got {got}")
        imu = np.asarray(imu, dtype=np.float32)
        if imu.shape != (IMU_SIZE,):
            raise ValueError(f"imu must hold {IMU_SIZE} values (velocity, acceleration, quaternion), got {imu.shape}")
        bad = np.flatnonzero(~np.isfinite(imu))
        if bad.size:
            raise ValueError(f"imu must be finite; got {imu[bad[0]]} at index {bad[0]}")
        return np.array(frame, order="C"), imu  # a copy: the graph never holds the caller's buffer

    def act(self, frame: np.ndarray, imu) -> np.ndarray:
        """The actor's action in [-1, 1] (the env's action), ``[2]`` float32.

        Raises:
            PilotOutputError: the graph's action is not 2 finite values in [-1, 1]; the history stays as it
                was (see the class doc).
        """
        frame, imu = self._check(frame, imu)
        action, history = self._run(frame, imu, self._history.copy(), self._first)
        action = np.asarray(action, dtype=np.float32)
        if action.shape != (2,) or not np.all(np.isfinite(action)) or np.any(np.abs(action) > 1):
            raise PilotOutputError(
                f"the {self.backend} graph returned the action {action.tolist()}; a command is 2 finite values in "
                f"[-1, 1] (times max_speed = {self.spec.max_speed:g} m/s): tick refused, nothing sent"
            )
        if self.spec.stacked:
            history = np.asarray(history, dtype=np.float32)
            if history.shape != self._history.shape or not np.all(np.isfinite(history)):
                raise PilotOutputError(
                    f"the {self.backend} graph returned a history of shape {list(history.shape)} with non-finite "
                    f"values or of the wrong shape; expected finite {list(self._history.shape)}: tick refused"
                )
            self._history = history
        self._first = False
        return action

    def __call__(self, frame: np.ndarray, imu) -> np.ndarray:
        """``(vy, vz)`` in m/s."""
        return self.act(frame, imu) * self.spec.max_speed


def _torch_runner(module, spec: PilotSpec | None = None):
    spec = spec or module.spec

    def run(frame, imu, history, first):
        inputs = [torch.from_numpy(frame)]
        if spec.uses_imu:
            inputs.append(torch.from_numpy(imu))
        if spec.stacked:
            inputs += [torch.from_numpy(history), torch.tensor(bool(first))]
        with torch.no_grad():
            out = module(*inputs)
        if spec.stacked:
            return out[0].numpy(), out[1].numpy()
        return out.numpy(), None

    return run
