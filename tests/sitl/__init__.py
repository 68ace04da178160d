"""Tests against a real ArduCopter SITL (tests/sitl/conftest.py starts it)."""
