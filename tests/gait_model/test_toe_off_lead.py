"""When the trailing toe's contact ends: the plan's toe off less a fixed lead plus a fraction of
the double support (``gait_model.double_support.toe_contact_end_s``)."""

from __future__ import annotations

import math

import pytest

from gait_contract.errors import ConfigError
from gait_model.double_support import (
    TOE_OFF_LEAD_FRACTION_KEY,
    TOE_OFF_LEAD_KEY,
    TOE_OFF_LEAD_S,
    check_toe_off_lead,
    check_toe_off_lead_fraction,
    toe_contact_end_s,
)


@pytest.mark.parametrize('t0, toe, lead, fraction, end', [
    (1.0, 1.2, 0.06, 0.0, 1.14),          # the fixed lead alone
    (1.0, 1.2, 0.0, 0.25, 1.15),          # a quarter of the 0.2 s double support
    (1.0, 1.2, 0.02, 0.25, 1.13),         # the two add up
    (1.0, 1.3, 0.0, 0.4, 1.18),           # a longer double support: a longer lead
    (1.0, 1.05, 0.06, 0.0, 1.0),          # never before the step start
    (1.0, 1.2, 0.0, 0.0, 1.2),            # no lead: the detected toe off
    (1.0, 0.9, 0.0, 0.5, 0.9),            # (a toe off before the start adds no fraction)
])
def test_the_contact_ends_the_lead_before_the_toe_off(t0, toe, lead, fraction, end) -> None:
    assert toe_contact_end_s(t0, toe, lead, fraction) == pytest.approx(end, abs=1e-12)


def test_no_lead_returns_the_toe_off_exactly_and_the_defaults_are_the_fixed_lead() -> None:
    assert toe_contact_end_s(0.3, 0.4171, 0.0, 0.0) == 0.4171
    assert toe_contact_end_s(0.3, 0.5) == pytest.approx(0.5 - TOE_OFF_LEAD_S)


def test_the_lead_parameters_are_checked() -> None:
    assert check_toe_off_lead(0.06) == 0.06 and check_toe_off_lead(0) == 0.0
    assert check_toe_off_lead_fraction(0.45) == 0.45 and check_toe_off_lead_fraction(0) == 0.0
    for bad in (-0.01, math.nan, math.inf, 'x', None):
        with pytest.raises(ConfigError, match=TOE_OFF_LEAD_KEY):
            check_toe_off_lead(bad)
    for bad in (-0.1, 1.0, 1.5, math.nan, 'half'):
        with pytest.raises(ConfigError, match=TOE_OFF_LEAD_FRACTION_KEY):
            check_toe_off_lead_fraction(bad)

