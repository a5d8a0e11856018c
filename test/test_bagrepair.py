"""bag-repair: a bag cut off mid-write (recorder killed) becomes a readable rosbag2."""
import numpy as np
import pytest
from rosbags.rosbag2 import Reader, ReaderError

from hopper_sim.analysis.load import load_run
from hopper_sim.app import cli
from hopper_sim.model import conventions as cv
from hopper_sim.run.bag import read_messages
from hopper_sim.run.errors import BagError
from hopper_sim.run.rawbag import read_bag
from hopper_sim.run.runner import run, write_bag
from hopper_sim.run.scenario import load


@pytest.fixture(scope="module")
def source_bag(tmp_path_factory):
    sc = load("fig10")   # running: hip torques of both signs
    sc.duration = 3.0
    path = tmp_path_factory.mktemp("src") / "bag"
    write_bag(run(sc), path)
    return path


def _all(path):
    return [(topic, t) for topic, t, _ in read_messages(path)]


def _kill_like(src, dst, fraction):
    """What SIGKILL leaves: the storage file cut at a byte offset, no metadata.yaml."""
    dst.mkdir()
    mcap = next(src.glob("*.mcap"))
    data = mcap.read_bytes()
    (dst / mcap.name).write_bytes(data[:int(len(data) * fraction)])
    return dst


@pytest.mark.parametrize("fraction", [0.31, 0.77, 0.999])
def test_truncated_bag_is_rebuilt_and_opens_with_rosbags(source_bag, tmp_path, fraction):
    broken = _kill_like(source_bag, tmp_path / "bag", fraction)
    with pytest.raises((ReaderError, FileNotFoundError)):
        Reader(broken).open()          # as left on disk: unreadable (no metadata.yaml)
    rep = cli.main(["bag-repair", str(broken)])
    assert rep == 0
    with Reader(broken) as reader:     # now a proper rosbag2 with metadata and index
        n = reader.message_count
    original = _all(source_bag)
    repaired = _all(broken)
    assert n == len(repaired) > 0
    # Every recovered message is an original one, in order, and what is lost is a
    # tail: at most the cut-off part plus the one record the cut went through (a
    # chunk of <= 1 MiB, whose complete messages the reader still salvages).
    by_topic = {}
    for topic, t in original:
        by_topic.setdefault(topic, []).append(t)
    for topic in by_topic:
        got = [t for tp, t in repaired if tp == topic]
        assert got == by_topic[topic][:len(got)]
    size = next(source_bag.glob("*.mcap")).stat().st_size
    per_mib = len(original) * 2**20 / size
    assert len(repaired) >= fraction * len(original) - per_mib
    assert (tmp_path / "bag.broken").exists()   # the damaged original is kept
    # the rebuilt metadata names the bag format (rosbags' own alone would mean format 1,
    # the old hip sign): the torques read back as recorded
    assert read_bag(broken).custom_data == {cv.BAG_FORMAT_KEY: str(cv.BAG_FORMAT)}
    src, got = load_run(source_bag), load_run(broken)
    assert np.abs(src.tau).max() > 1.0
    np.testing.assert_array_equal(got.tau, src.tau[:got.n])
    np.testing.assert_array_equal(got.cmd_tau, src.cmd_tau[:got.n])


def test_nothing_recoverable_is_a_clear_error(tmp_path):
    d = tmp_path / "bag"
    d.mkdir()
    (d / "bag_0.mcap").write_bytes(b"\x89MCAP0\r\n")
    with pytest.raises(BagError):
        from hopper_sim.run.bagrepair import repair
        repair(d)
