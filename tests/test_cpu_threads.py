"""ThreadGovernor on a simulated machine: the unit time depends on the thread count and the load."""

from __future__ import annotations

import pytest
import torch

from m4depthu.cpu_threads import ThreadGovernor, candidate_counts, configure_cpu_threads

# Seconds per unit at each thread count (2 CPUs), as measured in kind on 2-vCPU VMs: quiet, two
# threads are faster; beside two busy processes they collapse while one thread keeps its share.
QUIET = {2: 1.0, 1: 1.3}
LOADED = {2: 14.0, 1: 1.6}


def run(governor: ThreadGovernor, table: dict[int, float], units: int, applied: list[int]) -> list[int]:
    """Feed ``units`` units; returns the thread count each ran at."""
    used = []
    for _ in range(units):
        count = applied[-1]
        used.append(count)
        governor.observe(table[count])
    return used


def make(**kwargs) -> tuple[ThreadGovernor, list[int]]:
    applied: list[int] = []
    governor = ThreadGovernor((2, 1), set_threads=applied.append, **kwargs).start()
    return governor, applied


def test_quiet_machine_settles_on_all_cpus_and_probing_costs_little():
    governor, applied = make()
    used = run(governor, QUIET, 1000, applied)
    assert used[-1] == 2 and governor.current == 2
    assert used.count(1) / len(used) < 0.03  # the first probe and the periodic ones only
    cost = sum(QUIET[c] for c in used) / (QUIET[2] * len(used))
    assert cost < 1.01


def test_load_arriving_moves_to_one_thread_within_a_few_units_and_back_when_it_goes():
    governor, applied = make(probe_every=50)
    run(governor, QUIET, 30, applied)
    assert governor.current == 2
    used = run(governor, LOADED, 400, applied)
    first_one = used.index(1)
    assert first_one <= 3  # two slow units fill the median, then the probe starts
    assert used[first_one : first_one + 10].count(1) >= 9
    # Under load: each periodic probe of 2 threads is abandoned after one unit.
    slowdown = sum(LOADED[c] for c in used[first_one + 10 :]) / (LOADED[1] * len(used[first_one + 10 :]))
    assert slowdown < 1.25
    assert max(LOADED[c] for c in used) / QUIET[2] <= 14.0
    back = run(governor, QUIET, 120, applied)
    assert back.index(2) <= 50 + 3 + 1  # the next periodic probe finds the CPUs free
    assert back[-60:].count(2) >= 55  # and it stays there, but for the periodic probes of one thread


def test_started_under_load_probes_after_warmup():
    governor, applied = make(warmup=2)
    used = run(governor, LOADED, 200, applied)
    assert used[:5] == [2, 2, 2, 2, 2]  # warm-up, then the first window
    assert used[5] == 1 and used[-20:].count(1) >= 19
    assert governor.history[0] == (5, 1, "first probe")
    assert used.count(2) <= 5 + 2  # the first window, then one unit per periodic probe


def test_a_probe_of_a_collapsing_count_is_abandoned_after_one_unit():
    governor, applied = make(warmup=0, probe_every=10)
    used = run(governor, {2: 1.0, 1: 5.0}, 40, applied)  # 1 thread is 5x slower: every probe stops at once
    probes = [h for h in governor.history if h[1] == 1]
    assert len(probes) >= 3 and governor.current == 2
    assert used.count(1) == len(probes)  # one unit per probe, not a window of three


def test_candidates_and_bad_options():
    assert candidate_counts(1) == (1,)
    assert candidate_counts(2) == (2, 1)
    assert candidate_counts(16) == (16, 8, 1)
    single = ThreadGovernor((1,), set_threads=lambda n: None).start()
    for _ in range(20):
        single.observe(1.0)
    assert single.current == 1 and not single.history
    with pytest.raises(ValueError, match="positive"):
        ThreadGovernor((0, 1))
    with pytest.raises(ValueError, match="slowdown"):
        ThreadGovernor((2, 1), slowdown=1.0)
    for bad in ("many", 0, -2, "2.5"):
        with pytest.raises(ValueError, match="cpu_threads"):
            configure_cpu_threads(bad)


def test_configure_fixed_and_torch_default():
    before = torch.get_num_threads()
    try:
        assert configure_cpu_threads(1) is None and torch.get_num_threads() == 1
        assert configure_cpu_threads("torch") is None and torch.get_num_threads() == 1  # left alone
        governor = configure_cpu_threads("auto")
        assert isinstance(governor, ThreadGovernor) and torch.get_num_threads() == governor.counts[0]
    finally:
        torch.set_num_threads(before)


def test_noisy_units_do_not_turn_into_probes():
    import random

    rng = random.Random(0)
    applied: list[int] = []
    governor = ThreadGovernor((2, 1), set_threads=applied.append).start()
    for _ in range(300):  # under load, each unit ±40 % around its count's time
        governor.observe(LOADED[applied[-1]] * rng.uniform(0.6, 1.4))
    reasons = [why for _, _, why in governor.history]
    assert reasons.count("slowdown") <= 1 and governor.current == 1


def test_depth_stream_reports_continuation_frames_only():
    from m4depthu.model.stream import DepthStream
    from tests.helpers import tiny_net

    class Recorder:
        def __init__(self):
            self.seconds = []

        def observe(self, seconds):
            self.seconds.append(seconds)

    recorder = Recorder()
    stream = DepthStream(tiny_net(), recorder)
    frame = {
        "image": torch.rand(1, 3, 64, 64),
        "rotation": torch.tensor([[1.0, 0.0, 0.0, 0.0]]),
        "translation": torch.tensor([[0.0, 0.0, 0.5]]),
        "focal": torch.tensor([[32.0, 32.0]]),
        "principal": torch.tensor([[32.0, 32.0]]),
    }
    with torch.inference_mode():
        for t in range(5):
            stream.step({**frame, "new_traj": t in (0, 3)})
    assert len(recorder.seconds) == 3 and all(s > 0 for s in recorder.seconds)  # frames 1, 2 and 4


@pytest.mark.parametrize("switch_margin", [0.1, 0.0])
def test_a_quiet_but_noisy_machine_stays_on_all_cpus(switch_margin):
    """Unit times drawn as measured for 64x64 training steps on a quiet 2-vCPU VM (2 threads
    0.47-0.62 s, 1 thread 0.53-0.81 s): without a margin a lucky window of one thread wins a
    periodic probe and keeps it for the next 150 units."""
    import random

    rng = random.Random(1)
    applied: list[int] = []
    governor = ThreadGovernor((2, 1), set_threads=applied.append, switch_margin=switch_margin).start()
    used = []
    for _ in range(3000):
        used.append(applied[-1])
        governor.observe(rng.uniform(0.47, 0.62) if applied[-1] == 2 else rng.uniform(0.53, 0.81))
    share_one = used.count(1) / len(used)
    if switch_margin:
        assert share_one < 0.03, share_one  # the probes only
        assert not [h for h in governor.history if h[2] == "fastest in probe" and h[1] == 1]
    else:
        assert share_one > 0.05, share_one  # what the margin prevents


def test_the_margin_does_not_hold_back_a_real_load():
    governor, applied = make()
    run(governor, QUIET, 30, applied)
    used = run(governor, {2: 1.7, 1: 1.45}, 60, applied)  # a load: two threads 1.7x slower, one thread now 15 % faster
    assert governor.current == 1 and used[-40:].count(1) >= 39
    # the load eases until one thread is only 5 % faster: the next periodic probe returns to two
    back = run(governor, {2: 1.05, 1: 1.0}, 160, applied)
    assert governor.current == 2 and back[-5:] == [2] * 5
    with pytest.raises(ValueError, match="switch_margin"):
        ThreadGovernor((2, 1), switch_margin=1.0)
