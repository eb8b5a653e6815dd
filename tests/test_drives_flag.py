"""The dashboard's drives flag says where the rig's motion departs from the proposal, and why."""

import math

from app.dashboard.drives import drives_text
from app.dashboard.plots import limits_in_words
from cueing.params import DEFAULT_PARAMS
from cueing.pipeline import simulate
from cueing.evaluation.scenarios import onset_suite


class _Frame:
    def __init__(self, err, limits=("", "", "")):
        self.motor_attitude_error_rad = err
        self.limit_active = limits


def test_the_flag_names_drives_behind_the_command_and_a_tilt_waiting_for_the_azimuth():
    assert drives_text(_Frame(0.0)) == ""
    assert "DRIVES BEHIND" in drives_text(_Frame(math.radians(2.0))) and "2.0 deg" in drives_text(_Frame(math.radians(2.0)))
    assert "AZIMUTH" in drives_text(_Frame(0.0, ("", "azimuth", "azimuth")))
    assert drives_text(_Frame(math.nan)) == ""
    assert "azimuth motor" in limits_in_words(("", "azimuth", "azimuth"))


def test_a_sway_step_from_level_raises_the_azimuth_flag_while_the_azimuth_swings_and_drops_it_after():
    _, frames = simulate(DEFAULT_PARAMS.replace(algorithm="classical"), onset_suite()["sway-step"])
    flags = [bool(drives_text(f)) for f in frames]
    assert any(flags) and not flags[-1]
    assert all("DRIVES BEHIND" not in drives_text(f) for f in frames)  # the drives realise the command
