"""``python -m sb3_pg``: the ``sb3-pg`` command (see :mod:`sb3_pg.cli`)."""

from sb3_pg.cli import main

if __name__ == "__main__":
    main()
