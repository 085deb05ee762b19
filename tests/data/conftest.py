"""Fixtures of the dataset tests: the MANO look-alike, re-exported from the hand tests (the
tiny generated dataset is in tests/conftest.py)."""

from tests.hand.conftest import mano_fixture  # noqa: F401  (re-exported pytest fixture)
