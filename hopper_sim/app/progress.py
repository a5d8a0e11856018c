"""Progress bars (tqdm) for long work: on a terminal only, and only after ~2 s.

A run of a few seconds or output piped to a file stays silent; a long one gets
one bar with rate and ETA on stderr, which tqdm clears and redraws in place.
"""
from __future__ import annotations

import sys
from typing import Any

#: seconds of work before a bar appears: shorter work ends before one would help
SHOW_AFTER_S = 2.0


class _Silent:
    """The no-bar stand-in (piped, --quiet): same calls, no output."""

    def update(self, n: float = 1) -> None:
        pass

    def set_postfix_str(self, text: str) -> None:
        pass

    def write(self, text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    def close(self) -> None:
        pass

    def __enter__(self) -> _Silent:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def bar(total: float, desc: str, unit: str = "it", quiet: bool = False,
        stream: Any = None) -> Any:
    """A tqdm bar on ``stream`` (stderr) if it is a terminal and not ``quiet``, else a
    silent stand-in.  ``total`` in ``unit`` (e.g. seconds of sim time)."""
    stream = sys.stderr if stream is None else stream
    if quiet or not getattr(stream, "isatty", lambda: False)():
        return _Silent()
    from tqdm import tqdm
    return tqdm(total=total, desc=desc, unit=unit, file=stream, delay=SHOW_AFTER_S,
                leave=False, dynamic_ncols=True,
                bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.0f}/{total:.0f} {unit} "
                           "[{elapsed}<{remaining}, {rate_fmt}]")
