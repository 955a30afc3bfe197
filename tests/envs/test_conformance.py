"""Every recorded Gymnax fixture, replayed through its port (see ``conformance.py``)."""

import pytest

from tests.envs.conformance import fixture_paths, replay

PATHS = fixture_paths()


@pytest.mark.parametrize("path", PATHS, ids=[p.stem for p in PATHS])
def test_port_reproduces_gymnax_transitions(path):
    checked = replay(path)
    assert checked > 0, f"{path.name}: no comparable transition recorded"
