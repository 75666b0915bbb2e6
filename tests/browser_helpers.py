"""The Chromium the browser tests drive (Playwright never downloads a browser here)."""

import os

CHROMIUM = os.environ.get("PROXOPS_CHROMIUM", "/usr/bin/chromium")
"""The Chromium executable: ``PROXOPS_CHROMIUM``, else Debian's ``/usr/bin/chromium``."""
