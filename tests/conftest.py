"""Test-wide settings: hypothesis examples are not timed (a shared 2-CPU runner stalls at
random; a property test checks values, and speed is measured in benchmarks)."""
from hypothesis import settings

settings.register_profile("msv-hil", deadline=None)
settings.load_profile("msv-hil")
