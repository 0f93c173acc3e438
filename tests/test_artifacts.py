"""The shipped starting point (artifacts/stm_quick) works on a fresh clone, with no training."""

import subprocess
import sys
from pathlib import Path

import pytest

from torchrl_vaenav.agent_io import load_agent
from torchrl_vaenav.evaluation import fly_policy

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "artifacts" / "stm_quick"


def test_the_shipped_agent_loads_and_flies():
    agent = load_agent(SHIPPED / "agent.pt")
    assert agent.config.model.name == "stm" and agent.frames == 4000
    env = agent.make_env(seed=0)
    record = fly_policy(env, agent.actor, [20_000], progress=False)[0]
    env.close()
    assert record.steps > 1


def test_evaluate_recipe_on_the_shipped_agent(tmp_path):
    out = subprocess.run(
        [sys.executable, "recipes/evaluate.py", SHIPPED / "agent.pt", "--flights", "1", "--out", tmp_path],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert "| stm (stm_quick/agent.pt" in out.stdout and (tmp_path / "train.md").is_file()


def fly_video(*args, prelude: str = ""):
    code = f"{prelude}import runpy, sys\nsys.argv = ['fly_video.py', *{[str(a) for a in args]!r}]\n"
    code += "runpy.run_path('recipes/fly_video.py', run_name='__main__')\n"
    return subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=600)


def test_fly_video_recipe_writes_gif_and_mp4_of_the_shipped_agent(tmp_path):
    iio = pytest.importorskip("imageio.v3")
    gif, mp4 = tmp_path / "flight.gif", tmp_path / "flight.mp4"
    out = fly_video(SHIPPED / "agent.pt", "--max-steps", "3", "--out", gif, "--mp4", mp4)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.startswith("3 frames") and f"wrote {gif} and {mp4}" in out.stdout
    # camera, VAE depth, true depth (3 x 144 rows) + colour bar, chase view, track map: the same frames in both
    assert iio.imread(gif, index=None).shape[:3] == (3, 432, 1098)
    assert iio.imread(mp4, plugin="FFMPEG", index=None).shape == (3, 432, 1098, 3)


def test_fly_video_without_the_mp4_writer_names_the_extra(tmp_path):
    gif = tmp_path / "flight.gif"
    # as if imageio-ffmpeg were not installed
    out = fly_video(
        SHIPPED / "agent.pt",
        "--out",
        gif,
        "--mp4",
        tmp_path / "f.mp4",
        prelude="import sys\nsys.modules['imageio_ffmpeg'] = None\n",
    )
    lines = [line for line in out.stderr.splitlines() if not line.startswith("pybullet build time")]
    assert out.returncode == 2 and lines == [
        "error: writing an MP4 needs imageio and imageio-ffmpeg (imageio_ffmpeg is missing): "
        'pip install "torchrl_vaenav[video]"'
    ]
    assert not gif.exists()  # stopped before the flight
    bad = fly_video(SHIPPED / "agent.pt", "--mp4", tmp_path / "f.avi")
    assert bad.returncode == 2 and "--mp4 must end in .mp4" in bad.stderr


BEST = ROOT / "artifacts" / "best"


def test_the_best_pilot_finishes_its_first_test_flights():
    """The shipped best pilot flies the train corridor to its end from the first test seeds."""
    agent = load_agent(BEST / "agent.pt")
    assert agent.config.plan.recipe == "spread" and agent.frames == 40_000
    env = agent.make_env(seed=20_000)
    records = fly_policy(env, agent.actor, [20_000, 20_001], progress=False)
    env.close()
    assert all(r.success and r.obstacles_passed == 9 for r in records)


def test_the_best_pilots_card_states_what_its_test_flights_measured():
    from torchrl_vaenav.evaluation import summarise
    from torchrl_vaenav.evaluation.records import records_from_json

    card = (BEST / "README.md").read_text()
    for stem in ("train", "rearranged"):
        (records,) = records_from_json((BEST / "eval" / f"{stem}.records.json").read_text()).values()
        s = summarise(records, 9)
        finished = sum(r.success for r in records)
        row = next(line for line in card.splitlines() if line.startswith(f"| {stem} ("))
        assert f"**{100 * s['success_rate']:.1f}%**" in row and f"({finished} of {len(records)})" in row
        assert f"| {s['average_distance_m']:.1f} [" in row and f"| {100 * s['average_avoidance_rate']:.1f}% [" in row
