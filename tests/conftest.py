"""Suite-wide test settings."""
import os

from hypothesis import settings

# CI runs the property tests on a fixed example sequence (reproducible); developers
# get fresh random examples on every run (set HYPOTHESIS_PROFILE=ci to reproduce CI).
settings.register_profile("ci", derandomize=True)
settings.register_profile("dev")
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci" if os.environ.get("CI") else "dev"))
