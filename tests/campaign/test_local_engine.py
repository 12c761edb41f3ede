"""The local engine's own failure modes: workers that cannot start stop the campaign instead of
recording every run as failed; a death's exit code is named."""

import os
import signal

import pytest

from canopies_drake.campaign import local
from canopies_drake.campaign.local import LocalEngine, WorkerStartError, death_cause
from canopies_drake.campaign.worker import Job


def test_workers_that_die_before_they_are_ready_stop_the_campaign(tmp_path, monkeypatch):
    monkeypatch.setattr(local, "_serve", os.abort)  # a worker that dies in its start-up
    engine = LocalEngine(workers=1, log_dir=tmp_path)
    with pytest.raises(WorkerStartError, match="3 campaign workers died before they were ready"):
        list(engine.run([Job(0, "home_pose", [], {})]))


@pytest.mark.parametrize(
    "exitcode, cause",
    [
        (-signal.SIGABRT, "worker died: signal SIGABRT"),
        (-signal.SIGSEGV, "worker died: signal SIGSEGV"),
        (-signal.SIGKILL, "worker died: signal SIGKILL (killed: out of memory, or by hand)"),
        (1, "worker died: exit status 1"),
    ],
)
def test_a_death_is_named_by_its_signal_or_status(exitcode, cause):
    assert death_cause(exitcode) == cause
