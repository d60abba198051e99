"""``python -m formfly``: the same as the ``formfly`` command."""

from formfly.cli import run

run()
