import os

from hypothesis import settings

# the tests choose between the ahead-of-time kernels and numba's JIT themselves (test_aot.py): a build made by
# `proxops compile` in this checkout must not change which path the other tests take
os.environ.setdefault("PROXOPS_AOT", "0")
# nor may a command under test build the kernels on its own (a minute; `proxops compile` builds them)
os.environ.setdefault("PROXOPS_AUTO_BUILD", "0")


settings.register_profile("ci", derandomize=True, deadline=None, max_examples=60)
settings.register_profile("dev", deadline=None, max_examples=100)
settings.load_profile("ci" if os.environ.get("CI") else "dev")
