"""pytest set-up shared by every rigsync test: paths, and the helpers in tests/rigtest.py on sys.path."""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import pytest  # noqa: E402

# `make test` runs pytest on every core (pytest-xdist, `-n N --dist loadgroup`, tests/suite.py). A module's tests
# stay together on one worker; modules that share something host-wide share a group, so they never run at the
# same time: the host's socket-buffer sysctls (every `rigsync sim` with a camera raises and restores them, and
# test_demo_leftovers checks they are restored), the services' default LCM bus (port 7667), and a fixed port two
# modules use. A new module that runs `rigsync sim`, the services on their default bus, or changes host state
# joins the first group here.
SHARED_STATE_GROUPS = {
    "host-sysctl-and-default-bus": {
        "test_demo_leftovers", "test_rig_sim", "test_rig_trigger", "test_hardening", "test_lcm_confined",
        "test_cxx_services", "test_install", "test_appliance", "test_tools_wheel", "test_demo_truth",
    },
    "lcm-port-7710": {"test_rovins_service", "test_golden_rovins"},
    "lcm-port-7740": {"test_tags_service", "test_tags_camera"},
}


def xdist_group_of(module_name):
    short = module_name.rsplit(".", 1)[-1]
    return next((g for g, mods in SHARED_STATE_GROUPS.items() if short in mods), short)


def pytest_collection_modifyitems(config, items):
    for item in items:
        item.add_marker(pytest.mark.xdist_group(xdist_group_of(item.module.__name__)))


@pytest.fixture
def private_lcm_net():
    """The test on a network of its own (rigsync.netns.private_thread): its services and LCM handles see only each
    other, whatever else on the machine uses the same group and port (a bench's orphaned rigsync-estimator on 7750
    doubled every pose of test_estimator_live). Where no namespace can be made, the host's network."""
    from rigsync import netns
    with netns.private_thread() as private:
        yield private
