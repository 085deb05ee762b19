"""The validation samples of a training run: made when the dataset's ``val`` split has some, else a warning."""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from pathlib import Path

from torch.utils.data import Dataset

log = logging.getLogger(__name__)


def validation_samples(data: str | Path, categories: Sequence[str], what: str,
                       make: Callable[[], Dataset]) -> Dataset | None:
    """``make()``'s validation samples, or None with a warning line naming the reason when the ``val`` split of the
    dataset ``data`` has no instance of ``categories`` (empty: of any category); the run then picks its best
    checkpoint by the training loss. Any error of ``make`` is raised, never taken for a missing split.

    Args:
        data: a chord dataset. categories: the run's categories. what: the network, for the warning.
        make: builds the validation samples.
    """
    from chord.data import comic_format as fmt

    wanted = set(categories)
    instances = [i for i in fmt.read_manifest(Path(data))["splits"].get("val", [])
                 if not wanted or i.rsplit("-", 1)[0] in wanted]
    if not instances:
        of = f" of {', '.join(categories)}" if categories else ""
        log.warning(f"{data}: no validation for {what}: the dataset's val split has no instances{of}; the best "
                    "checkpoint is picked by the training loss")
        return None
    return make()
