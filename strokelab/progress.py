"""Progress bars for the app layer (tqdm); stages only see a callback ``progress(done, total)``."""
from __future__ import annotations

import sys

from tqdm import tqdm


def tqdm_factory(enabled: bool = True):
    """Return ``factory(stage_name) -> callback(done, total)`` drawing one tqdm bar per stage."""
    bars: dict = {}

    def factory(name: str):
        if not enabled or not sys.stderr.isatty():
            return None

        def callback(done, total):
            bar = bars.get(name)
            if bar is None:
                bar = bars[name] = tqdm(total=total, desc=name, leave=False, unit="", file=sys.stderr)
            bar.n = done
            bar.refresh()
            if done >= total:
                bar.close()

        return callback

    return factory
