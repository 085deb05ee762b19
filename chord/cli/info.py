"""``chord info``: versions, the hand backend in use, GPU visibility."""

from __future__ import annotations

import platform
import sys

from chord.cli.options import add_hand_options, load_hand_backend
from chord.cli.registry import CLIError, command


@command("info", help="versions, hand model backend in use, whether a GPU is visible", arguments=add_hand_options)
def cmd_info(args) -> int:
    """``chord info``: versions, the hand backend in use, GPU visibility."""
    import numpy
    import torch
    import torchvision

    import chord

    print(f"chord        {chord.__version__}")
    print(f"python       {platform.python_version()} ({sys.executable})")
    print(f"torch        {torch.__version__}")
    print(f"torchvision  {torchvision.__version__}")
    print(f"numpy        {numpy.__version__}")
    try:
        hand = load_hand_backend(args)
        detail = f"{hand.num_vertices} vertices, {len(hand.faces)} faces"
        print(f"hand model   {hand.backend} ({detail}; {hand.metadata.get('path', '')})")
    except (CLIError, OSError, ValueError) as e:
        print(f"hand model   {args.hand}: unavailable ({e})")
    print(f"gpu          {gpu_line()}")
    print(f"cpu threads  {torch.get_num_threads()}")
    return 0


def gpu_line() -> str:
    """What ``chord info`` says of the GPUs: ``yes: <their names>`` or ``none visible (CPU only)``."""
    import torch

    if torch.cuda.is_available():
        return "yes: " + ", ".join(torch.cuda.get_device_name(i) for i in range(torch.cuda.device_count()))
    return "none visible (CPU only)"
