"""``python -m sb3_pg``: the ``sb3-pg`` command (see :mod:`sb3_pg.zoo.cli`)."""

from sb3_pg.zoo.cli import main

if __name__ == "__main__":
    main()
