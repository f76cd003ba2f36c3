"""Progress bars on stderr (tqdm's), shared by the commands that run many simulations."""

from __future__ import annotations

import contextlib
import sys


@contextlib.contextmanager
def progress_bar(total: int, unit: str, quiet: bool = False):
    """A bar of ``total`` items on stderr; yields ``update(done, total)`` (a sweep's
    ``progress``)."""
    if quiet:
        yield None
        return
    bar = _tqdm(total=total, unit=unit.rstrip("s"))
    try:
        yield lambda done, _total: bar.update(done - bar.n)
    finally:
        bar.close()


def _tqdm(**kwargs):
    """A progress bar on stderr that appears only for runs longer than two seconds."""
    from tqdm import tqdm

    return tqdm(file=sys.stderr, delay=2.0, dynamic_ncols=True, **kwargs)


class TimeBar:
    """Progress of a run in simulated seconds, as the runner's ``progress`` callback."""

    def __init__(self, total_s: float) -> None:
        self.bar = _tqdm(total=round(total_s, 3), unit="s", unit_scale=False,
                         bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} s simulated "
                         "[{elapsed}<{remaining}]")

    def __call__(self, t_s: float, total_s: float) -> None:
        self.bar.update(round(t_s, 3) - self.bar.n)

    def close(self) -> None:
        self.bar.close()

