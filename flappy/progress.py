"""Progress bars that finish cleanly, in a terminal and in a notebook.

Every long loop of the library (demonstrations, training, evaluation) counts through
:func:`progress_bar`. It closes the bar at the count reached (an evaluation whose
episodes all end before step 1000 is finished, not failed) and also when the loop
raises. In a notebook the live bar is a widget; when it closes, its output is replaced
by one line of text, so a saved notebook, an answer key or nbgrader's feedback shows
"train: 2000 steps in 59.3 s" instead of a widget that can no longer be displayed, or
the "0%" text nbconvert keeps for it.
"""

from __future__ import annotations

import time
from contextlib import contextmanager


def _notebook_bar_class(tqdm_class) -> bool:
    try:
        from tqdm.notebook import tqdm as notebook_tqdm
    except ImportError:  # pragma: no cover - tqdm always ships it; ipywidgets may be missing
        return False
    return isinstance(tqdm_class, type) and issubclass(tqdm_class, notebook_tqdm)


@contextmanager
def progress_bar(total: int, desc: str, enabled: bool = True, unit: str = "step"):
    """A ``tqdm.auto`` bar of ``total`` steps, closed at its real count on exit; yields the bar."""
    from tqdm.auto import tqdm

    in_notebook = enabled and _notebook_bar_class(tqdm)
    if in_notebook:
        from IPython.display import display

        bar = tqdm(total=total, desc=desc, unit=unit, leave=False, display=False)
        handle = display(bar.container, display_id=True)
    else:
        bar = tqdm(total=total, desc=desc, unit=unit, disable=not enabled, leave=False)
        handle = None
    start = time.perf_counter()
    stopped = True
    try:
        yield bar
        stopped = False
    finally:
        reached, planned = bar.n, bar.total
        bar.total = bar.n  # finished where it stopped, so it is never drawn as a failure
        bar.close()
        if handle is not None:
            from IPython.display import Pretty

            seconds = time.perf_counter() - start
            end = f"stopped at {reached} of {planned} {unit}s" if stopped else f"{reached} {unit}s"
            handle.update(Pretty(f"{desc}: {end} in {seconds:.1f} s"))
