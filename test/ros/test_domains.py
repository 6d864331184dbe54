"""Each test process its own ROS domain: no two workers of one run share one."""

from __future__ import annotations

import os

from test.ros.conftest import DOMAINS, process_domain_id


def test_the_workers_of_one_run_never_share_a_domain():
    for run in ("a1b2c3", "ffff0000", "x"):
        domains = [
            process_domain_id({"PYTEST_XDIST_WORKER": f"gw{n}", "PYTEST_XDIST_TESTRUNUID": run})
            for n in range(DOMAINS)
        ]
        assert sorted(domains) == list(range(DOMAINS)), run  # all distinct, all within 0-101


def test_a_lone_process_takes_its_pids_domain():
    assert process_domain_id({}, pid=4242) == 4242 % 102
    assert process_domain_id({}) == os.getpid() % 102 == int(os.environ["ROS_DOMAIN_ID"])
