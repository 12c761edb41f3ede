"""Runner pieces that need no simulation: the harvest verdict's help sequence (each help
request, then its guided phase, then a cut) and the frozen heap around a simulation."""

import gc

import pytest

from canopies_drake.runner import frozen_heap, help_sequence_ok


def test_help_is_followed_by_the_guided_phase_before_the_cut():
    assert help_sequence_ok(["transition", "help_request", "guided_end", "grasp", "cut", "release"])
    # A bunch harvested on its own before the one that needed help does not count against it.
    autonomous_first = ["grasp", "cut", "release", "help_request", "guided_end", "cut", "release"]
    assert help_sequence_ok(autonomous_first)
    # Two bunches that needed help, each guided in turn.
    assert help_sequence_ok(["help_request", "guided_end", "cut", "release"] * 2)


def test_a_cut_before_the_guided_phase_ends_fails():
    assert not help_sequence_ok(["help_request", "cut", "guided_end", "release"])
    assert not help_sequence_ok(["help_request", "guided_end", "cut", "help_request", "release"])
    assert not help_sequence_ok(["help_request"])  # never guided to the end
    assert not help_sequence_ok(["cut", "release"])  # no help asked: nothing to check


def test_the_heap_is_frozen_only_while_simulating():
    assert gc.get_freeze_count() == 0
    with frozen_heap():
        assert gc.get_freeze_count() > 0  # the objects alive before the block
        assert gc.isenabled()  # new objects are still collected
    assert gc.get_freeze_count() == 0
    with pytest.raises(KeyboardInterrupt), frozen_heap():
        raise KeyboardInterrupt  # Ctrl-C in a run: the heap is unfrozen all the same
    assert gc.get_freeze_count() == 0
