"""``python -m eqa``: the ``eqa`` command (``torchrun ... -m eqa train nav ...`` uses this)."""

from eqa.cli.main import app

app(prog_name="eqa")
