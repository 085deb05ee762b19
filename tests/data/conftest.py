"""Fixtures shared by the dataset tests (the MANO look-alike comes from the hand tests)."""

from tests.hand.conftest import mano_fixture  # noqa: F401  (re-exported pytest fixture)
