"""StreamShardSampler and contiguous_shards: which sample indices each rank gets."""

import pytest

from m4depthu.data.stream_shard_sampler import StreamShardSampler, contiguous_shards


@pytest.mark.parametrize("sizes,replicas", [([5, 3, 7, 2], 2), ([1] * 9, 4), ([10], 3), ([4, 4, 4], 1)])
def test_shards_are_contiguous_whole_groups_covering_everything_once(sizes, replicas):
    shards = contiguous_shards(sizes, replicas)
    assert len(shards) == replicas
    flat = [i for shard in shards for i in shard]
    assert flat == list(range(sum(sizes)))  # every item exactly once, in order
    starts = {0}
    for size in sizes:
        starts.add(max(starts) + size)
    for shard in shards:
        if len(shard):
            assert shard.start in starts and shard.stop in starts  # never cuts a trajectory


def test_balanced_by_items():
    assert [len(s) for s in contiguous_shards([1] * 9, 3)] == [3, 3, 3]
    assert list(StreamShardSampler([2, 2, 2, 2], num_replicas=2, rank=1)) == [4, 5, 6, 7]


def test_first_frame_is_the_global_stream_position_of_the_shard():
    sizes = [5, 3, 4, 4]  # trajectories of 5, 3, 4, 4 frames
    starts = [StreamShardSampler(sizes, num_replicas=2, rank=r).first_frame for r in range(2)]
    assert starts == [0, 8]
    windows = [StreamShardSampler([1] * 6, num_replicas=3, rank=r, frames_per_item=4).first_frame for r in range(3)]
    assert windows == [0, 8, 16]
