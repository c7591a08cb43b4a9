"""Test-wide isolation: every DDS participant a test makes stays on localhost, in a leased domain."""

import os
import signal

import netns
import pytest
from hypothesis import HealthCheck, settings

from mtd_bringup.processes import DomainLease, clean_shared_memory

# The fuzz tests (test_fuzz.py): a bounded number of examples in `make test`, thousands in a nightly run
# (HYPOTHESIS_PROFILE=nightly, README "Testing"). No deadline: one core shared with other work makes
# single examples slow now and then; each test bounds its own time where a hang is what it looks for.
_FUZZ = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
             print_blob=True)
# `make test` (and so CI) draws the same examples every time, so a red run is a change's doing, not the
# luck of the draw; the nightly profile draws new ones and is where new failures are looked for.
settings.register_profile('bounded', max_examples=60, derandomize=True, **_FUZZ)
settings.register_profile('nightly', max_examples=5000, **_FUZZ)
settings.load_profile(os.environ.get('HYPOTHESIS_PROFILE', 'bounded'))

# A shell starts a background job (`make test &`, a CI step's) with SIGINT ignored, and every process it starts
# inherits that: the tests that Ctrl-C a process of theirs need it to hear SIGINT as a user's would.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.pop('ROS_LOCALHOST_ONLY', None)

# `make test` runs the tests side by side in worker processes (pytest-xdist, `--dist loadgroup`): a module-scoped
# fixture is made once in every worker that runs a test using it. The tests that use these fixtures, dear ones or
# ones that change what a test elsewhere would see, run on one worker: their module's group.
ONE_WORKER = {
    'test_plugins': ('greedy',),            # installs examples/mtd-greedy into the venv, uninstalls it after
    'test_dask': ('reference',),            # the sweep every other way of running it must reproduce
    'test_replay_report': ('launch_bag', 'sim_bag', 'any_bag'),    # a recorded distributed run and a sim's bag
    'test_report_html': ('run_bag', 'page', 'browser'),             # a 1000-step bag, its page, headless Chromium
    'test_reproducible': ('sim_bags',),     # three sim bags compared byte for byte
    'test_benchmarks': ('quick_runs',),     # every benchmark's quick run, two lanes of its own
}


def pytest_collection_modifyitems(items):
    for item in items:
        module = item.path.stem
        if set(ONE_WORKER.get(module, ())) & set(item.fixturenames):
            item.add_marker(pytest.mark.xdist_group(module))


@pytest.hookimpl(tryfirst=True)
def pytest_pyfunc_call(pyfuncitem):
    """A test marked private_shm runs again in a /dev/shm of its own (netns.run_test_in_private_shm)."""
    if pyfuncitem.get_closest_marker('private_shm') is None or netns.PRIVATE_SHM_ENV in os.environ:
        return None
    netns.skip_unless_root()
    outcome, output = netns.run_test_in_private_shm(pyfuncitem.nodeid, pyfuncitem.config.rootpath)
    if outcome == 'skipped':
        reason = next((line for line in output.splitlines() if line.startswith('SKIPPED')), output)
        pytest.skip(f'in a private /dev/shm: {reason}')
    if outcome != 'passed':
        pytest.fail(f'in a private /dev/shm:\n{output}', pytrace=False)
    return True


@pytest.fixture(scope='session', autouse=True)
def _own_domain():
    """The test process itself holds a domain, so an in-process rclpy context never hears a run.

    Shared-memory ports that killed Fast DDS participants left behind (by an
    earlier session, or a test that SIGKILLs a node) are cleaned before and after.
    """
    clean_shared_memory(dict(os.environ))
    with DomainLease() as lease:
        os.environ['ROS_DOMAIN_ID'] = str(lease.domain_id)
        yield lease.domain_id
    clean_shared_memory(dict(os.environ))


@pytest.fixture
def domain():
    """A fresh leased ROS_DOMAIN_ID for one test's graph."""
    with DomainLease() as lease:
        yield lease.domain_id
