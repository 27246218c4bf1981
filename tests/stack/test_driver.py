"""The stack driver on real zenoh sessions (loopback, multicast off), without services."""

import threading

import pytest
import zenoh

from slipguard.bus.config import BusConfig, endpoint, free_ports
from slipguard.bus.keys import Keys
from slipguard.stack.driver import TRIAL_SERVICES, StackDriver, TrialError

PREFIX = "slipguard/driver-test"


def _session(name: str, listen=(), connect=()) -> zenoh.Session:
    conf = BusConfig(name=name, prefix=PREFIX, listen=listen, connect=connect).zenoh()
    return zenoh.open(conf)


def test_a_joining_driver_waits_for_every_token_and_names_the_missing_one():
    """A session that joins a stack sees each service once its token is there: the driver
    waits for a token declared late (a slow service, or tokens that reach a fresh session
    late), and after its timeout names the service that never came."""
    keys = Keys(PREFIX)
    ep = endpoint(free_ports(1)[0])
    with _session("stack", listen=(ep,)) as stack, _session("joiner", connect=(ep,)) as joiner:
        tokens = [stack.liveliness().declare_token(keys.alive(s)) for s in TRIAL_SERVICES[:-1]]
        driver = StackDriver(joiner, keys)
        with pytest.raises(TrialError, match="no liveliness token from arm after 0.5 s"):
            driver.wait_present(timeout_s=0.5)
        declared = threading.Event()

        def late() -> None:
            tokens.append(stack.liveliness().declare_token(keys.alive("arm")))
            declared.set()

        threading.Timer(1.0, late).start()
        driver.wait_present(timeout_s=600.0)  # returns only once the arm's token is seen
        assert declared.is_set()
        driver.close()
        for t in tokens:
            t.undeclare()
