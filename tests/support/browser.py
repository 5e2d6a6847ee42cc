"""Headless Chromium for the browser tests: the package's own DevTools driver."""

from lumptrack.viz._browser import (
    CHROMIUM_FLAGS,
    HeadlessChromium,
    PageReport,
    find_chromium,
)

__all__ = ["CHROMIUM_FLAGS", "HeadlessChromium", "PageReport", "find_chromium"]
