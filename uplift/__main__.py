"""``python -m uplift train ...`` = ``uplift train ...`` (also under ``torchrun -m``)."""

from .cli import main

if __name__ == "__main__":
    raise SystemExit(main())
