"""Property-based tests: arbitrary actions, layouts, configurations, transform inputs, Pilot inputs and
checkpoint bytes either work or fail with a ValueError/CheckpointError that names the bad value."""

import dataclasses
import io
import pickle

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from torchrl_vaenav.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from torchrl_vaenav.config import TrainConfig, validate
from torchrl_vaenav.models import ConvVAE
from torchrl_vaenav.sim import CorridorSim, parse_order
from torchrl_vaenav.transforms import VAEEncode

SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
floats = st.floats(allow_nan=True, allow_infinity=True, width=32)


@pytest.fixture(scope="module")
def sim():
    s = CorridorSim(width=32, height=16, seed=0)
    yield s
    s.close()


@SETTINGS
@given(action=hnp.arrays(np.float32, st.sampled_from([(2,), (1,), (3,), (2, 1), ()]), elements=floats))
def test_actions(sim, action):
    if sim.done or sim.steps == 0:
        sim.reset(seed=0)
    if action.shape == (2,) and np.all(np.isfinite(action)):
        sim.step(action)  # finite values outside [-1, 1] are clipped, never refused
        return
    with pytest.raises(ValueError, match=r"action (has shape|\[.*\] holds NaN or inf)"):
        sim.step(action)


@SETTINGS
@given(action=st.one_of(st.lists(st.integers(-3, 3), min_size=2, max_size=2), st.text(max_size=3)))
def test_non_float_actions(sim, action):
    if sim.done or sim.steps == 0:
        sim.reset(seed=0)
    with pytest.raises(ValueError, match="action has dtype"):
        sim.step(action)


layouts = st.one_of(
    st.text(alphabet="0123456789-trainedomx ", max_size=12),
    st.lists(st.one_of(st.integers(-2, 12), st.floats(allow_nan=True), st.booleans()), max_size=11),
)


@SETTINGS
@given(spec=layouts)
def test_layouts(spec):
    try:
        out = parse_order(spec)
    except ValueError as err:
        assert "accepted:" in str(err)
        return
    if isinstance(out, str):
        assert out in ("train", "rearranged", "random")
    else:
        assert len(set(out)) == len(out) and all(1 <= i <= 9 for i in out)


NUMERIC_FIELDS = [
    ("model", "frames"),
    ("env", "control_hz"),
    ("vae", "beta"),
    ("vae", "lr"),
    ("vae", "batch_size"),
    ("vae", "warmup_updates"),
    ("collector", "total_frames"),
    ("collector", "init_random_frames"),
    ("collector", "exploration_scale"),
    ("replay_buffer", "capacity"),
    ("replay_buffer", "batch_size"),
    ("optim", "actor_lr"),
    ("optim", "gamma"),
    ("optim", "tau"),
    ("optim", "utd_ratio"),
    ("eval", "flights"),
]
values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(10**9), 10**9),
    st.booleans(),
    st.none(),
    st.text(max_size=4),
)


@SETTINGS
@given(field=st.sampled_from(NUMERIC_FIELDS), value=values)
def test_configs(field, value):
    cfg = TrainConfig()
    group, name = field
    setattr(getattr(cfg, group), name, value)
    try:
        validate(cfg)
    except ValueError as err:
        assert f"{group}.{name}" in str(err) or "replay_buffer" in str(err) or "vae.batch_size" in str(err)
        return
    assert getattr(getattr(cfg, group), name) == value  # accepted values are kept, never coerced


def _config_fields() -> list[str]:
    """Every field of TrainConfig, as the dotted path the command line uses (``seed``, ``optim.gamma``)."""
    paths = []
    for f in dataclasses.fields(TrainConfig):
        default = getattr(TrainConfig(), f.name)
        if dataclasses.is_dataclass(default):
            paths += [f"{f.name}.{g.name}" for g in dataclasses.fields(default)]
        else:
            paths.append(f.name)
    return paths


CONFIG_FIELDS = _config_fields()
any_values = st.one_of(
    values,
    st.lists(st.integers(-2, 12), max_size=4),
    st.sampled_from(["train", "cpu", "auto", "wandb", "csv", "local", "main", "terminal", "truncate", "gaussian"]),
)


def _leaves(data: dict, prefix: str = "") -> set[str]:
    """The dotted path of every value a configuration holds, nested groups walked down to their leaves."""
    paths = set()
    for key, value in data.items():
        # a group is walked down; a field that holds a mapping (plan.flights, plan.sets: {} by default) is one value
        paths |= _leaves(value, f"{prefix}{key}.") if isinstance(value, dict) and value else {f"{prefix}{key}"}
    return paths


def test_every_config_field_is_covered():
    """The fields fuzzed below are exactly the values a configuration holds (as config.json writes them): none
    left out, and no group fuzzed as one value in place of its fields."""
    assert sorted(CONFIG_FIELDS) == sorted(_leaves(TrainConfig().to_dict()))
    assert len(CONFIG_FIELDS) == len(set(CONFIG_FIELDS))


@pytest.mark.parametrize("path", CONFIG_FIELDS)
@settings(max_examples=40, deadline=None)
@given(value=any_values)
def test_every_config_field(path, value):
    """Any value in any field: accepted and kept as it is, or refused by a ValueError that names the field."""
    cfg = TrainConfig()
    group, _, name = path.rpartition(".")
    owner = getattr(cfg, group) if group else cfg
    setattr(owner, name, value)
    try:
        validate(cfg)
    except ValueError as err:
        assert path in str(err), f"{path}={value!r}: {err}"
        return
    assert getattr(owner, name) == value, f"{path}={value!r} was coerced to {getattr(owner, name)!r}"


@pytest.fixture(scope="module")
def encode():
    return VAEEncode(ConvVAE())


@SETTINGS
@given(shape=st.lists(st.integers(0, 80), min_size=1, max_size=5), dtype=st.sampled_from([torch.uint8, torch.float32]))
def test_transform_inputs(encode, shape, dtype):
    pixels = torch.zeros(shape, dtype=dtype)
    ok = len(shape) >= 3 and tuple(shape[-3:]) == (3, 72, 178) and all(s > 0 for s in shape)
    if ok:
        assert encode._apply_transform(pixels).shape == (*shape[:-3], 32)
        return
    with pytest.raises(ValueError, match="shape"):
        encode._apply_transform(pixels)


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    path = tmp_path_factory.mktemp("ckpt") / "c.pt"
    save_checkpoint(path, {"weights": torch.arange(100.0), "counters": {"frames": 3}}, kind="test")
    return path


@SETTINGS
@given(data=st.data())
def test_truncated_or_damaged_checkpoints(checkpoint, tmp_path_factory, data):
    raw = checkpoint.read_bytes()
    cut = data.draw(st.integers(0, len(raw) - 1))
    flip = data.draw(st.one_of(st.none(), st.integers(0, len(raw) - 1)))
    damaged = bytearray(raw[:cut]) if flip is None else bytearray(raw)
    if flip is not None:
        damaged[flip] ^= 0xFF
    path = tmp_path_factory.mktemp("bad") / "c.pt"
    path.write_bytes(bytes(damaged))
    try:
        out = load_checkpoint(path, kind="test")
    except CheckpointError as err:
        assert str(path) in str(err)
        return
    # a flipped byte the zip reader ignores (a header field, padding) can still load: then the content is
    # exactly what was saved, since the sha256 digest catches any change to a tensor, number or string
    assert flip is not None and torch.equal(out["weights"], torch.arange(100.0)) and out["counters"] == {"frames": 3}


class Exploit:
    def __reduce__(self):
        return (exec, ("import pathlib; pathlib.Path('PWNED').write_text('x')",))


@pytest.mark.filterwarnings("ignore:Detected pickle protocol")
def test_no_load_path_unpickles_arbitrary_objects(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    path = tmp_path / "evil.pt"
    torch.save({"kind": "test", "payload": Exploit()}, path)
    with pytest.raises(CheckpointError):
        load_checkpoint(path, kind="test")
    buffer = io.BytesIO()
    pickle.dump(Exploit(), buffer)
    (tmp_path / "evil2.pt").write_bytes(buffer.getvalue())
    with pytest.raises(CheckpointError):
        load_checkpoint(tmp_path / "evil2.pt", kind="test")
    assert not (tmp_path / "PWNED").exists()
