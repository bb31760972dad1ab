"""The bot's wall-clock guard."""

import time

import pytest

from jaxhrl.env.bot import BotTimeout, time_limit


def test_a_timeout_landing_in_a_callback_that_would_swallow_it_lands_in_the_body_instead():
    finished = []

    def _xla_gc_callback():  # the name of JAX's gc callback, whose exceptions Python only prints
        end = time.monotonic() + 0.3
        while time.monotonic() < end:
            pass
        finished.append(True)

    started = time.monotonic()
    with pytest.raises(BotTimeout):
        with time_limit(0.05):
            _xla_gc_callback()
            while True:  # the body is interrupted
                pass
    assert finished == [True]  # the callback was not
    assert time.monotonic() - started < 5
