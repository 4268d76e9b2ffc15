"""status.py: every status code declared once, each with its own message."""

from __future__ import annotations

import eltrack.controllers.base as controllers_base
import eltrack.plants.base as plants_base
import eltrack.status as status
from eltrack.result import status_text


def _codes() -> dict[str, int]:
    return {
        name: value
        for name, value in vars(status).items()
        if name.isupper() and isinstance(value, int) and not isinstance(value, bool)
    }


def test_the_codes_are_distinct_and_each_has_its_own_message():
    codes = _codes()
    assert set(codes) == set(status.__all__) - {"STATUS_MESSAGES", "STOPS_IN_THE_LOOP"}
    assert len(set(codes.values())) == len(codes)
    # One message per code and no message without a code.
    assert set(status.STATUS_MESSAGES) == set(codes.values())
    messages = list(status.STATUS_MESSAGES.values())
    assert all(isinstance(m, str) and m for m in messages)
    assert len(set(messages)) == len(messages)
    assert set(status.STOPS_IN_THE_LOOP) < set(codes.values())
    assert status.OK not in status.STOPS_IN_THE_LOOP


def test_the_layers_reexport_the_same_codes():
    # The names the controller and plant protocols export are the status module's objects,
    # not copies that could drift.
    for name in controllers_base.__all__:
        if name in status.__all__:
            assert getattr(controllers_base, name) is getattr(status, name), name
    assert plants_base.NONFINITE_PLANT is status.NONFINITE_PLANT
    assert status.STATUS_MESSAGES[status.NONFINITE_PLANT] == plants_base.NONFINITE_PLANT_MESSAGE


def test_every_stop_is_worded_by_its_message():
    for code, message in status.STATUS_MESSAGES.items():
        text = status_text(code, 1.5, 0.25)
        if code == status.OK:
            assert text == "ok"
        else:
            assert text.startswith(f"stopped at t = 1.5 s: {message}")
