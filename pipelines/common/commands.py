"""The machinery of the `oar` commands in cli.py: ``StageCommand`` (its options' defaults are the stage config's
fields; the commands' errors and stops by a signal reported in one line), ``option``, ``take`` (a command's
options to its config, by name), the checked parameter types and ``_fail``.

Light on purpose: click only at import; the stages and oar_data's signals and errors inside the methods, so
``oar --help`` imports none of them.
"""
from __future__ import annotations

import click


def _fail(e: Exception) -> None:
    raise click.ClickException(str(e)) from e


POSITIVE = click.IntRange(min=1)
COUNT = click.IntRange(min=0)
# Seeds and thread counts reach torch and numpy as C integers (the train seed times 100003, see pipelines.train).
SEED = click.IntRange(0, 2**31 - 1)
THREADS = click.IntRange(0, 4096)
# What --threads 0 means for every command that runs the model (pipelines.common.threads.choose_threads).
AUTO_THREADS = "0: the CPUs this process may use but one, at least 1"


class ConfigOption(click.Option):
    """An option whose default is the field of its name in its command's config dataclasses (``StageCommand``),
    shown in --help: the config says it once."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("show_default", True)
        super().__init__(*args, **kwargs)


def option(*param_decls: str, **kwargs):
    """``click.option`` of a ConfigOption (no ``default=``: the config's)."""
    return click.option(*param_decls, cls=ConfigOption, **kwargs)


class StageCommand(click.Command):
    """A command that builds the config dataclasses ``configs`` ("module:Class"). Its ConfigOptions take the
    defaults of their fields (the first class that has the field) when the command parses its arguments, its --help
    included: the stages are imported then, so `oar --help` imports none of them. It owns the commands' errors too."""

    def __init__(self, *args, configs: tuple[str, ...], **kwargs):
        super().__init__(*args, **kwargs)
        self.configs = configs

    def invoke(self, ctx: click.Context):
        """The command, its bad inputs reported in one line (``_fail``): every stage raises OARError or ValueError
        naming the file, the item and what was expected. So are a machine out of a resource (disk, file size
        limit, open files, memory: oar_data.errors.resource_error) and a stop by Ctrl-C or SIGTERM
        (oar_data.signals: one line, exit 130 or 143, after the stage's temporaries and lock went)."""
        from oar_data import signals
        from oar_data.errors import OARError, resource_error

        signals.install()
        try:
            return super().invoke(ctx)
        except BaseException as e:
            signum = signals.received()
            if signum is None and isinstance(e, KeyboardInterrupt):  # raised, not signalled: a Ctrl-C still
                signum = getattr(e, "signum", 2)
            if signum is not None and not isinstance(e, click.exceptions.Exit):
                # Whatever the stop unwound into (a worker pool broken by the same Ctrl-C included) is the stop.
                click.echo(f"\n{ctx.command_path}: {signals.stopped_message(signum, 'resume' in ctx.params)}", err=True)
                raise click.exceptions.Exit(128 + signum) from None
            if isinstance(e, (OARError, ValueError, FileExistsError)):
                _fail(e)
            if isinstance(e, Exception):
                where = getattr(e, "filename", None) or ctx.params.get("out") or ctx.command_path
                mapped = resource_error(where, e, "running " + ctx.command_path)
                if mapped is not None:  # out of open files (starting a worker) or memory: no file to blame
                    _fail(mapped)
            raise

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        import dataclasses
        import importlib

        from oar_data import signals

        # The stages' imports take seconds (torch): a signal then ends as in the command (one line, exit 130 /
        # 143), not as click's "Aborted!" (exit 1) or a kill (-15). Nothing is written yet.
        signals.install()
        try:
            defaults: dict = {}
            for path in reversed(self.configs):
                module, name = path.split(":")
                fields = dataclasses.fields(getattr(importlib.import_module(module), name))
                defaults.update({f.name: f.default for f in fields if f.default is not dataclasses.MISSING})
            for param in self.params:
                if isinstance(param, ConfigOption):
                    param.default = defaults[param.name]
            return super().parse_args(ctx, args)
        except KeyboardInterrupt as e:
            signum = signals.received() or getattr(e, "signum", 2)  # raised, not signalled: a Ctrl-C still
            click.echo(f"\n{ctx.command_path}: {signals.stopped_message(signum, '--resume' in args)}", err=True)
            raise click.exceptions.Exit(128 + signum) from None


class FloatRange(click.FloatRange):
    """click.FloatRange that also refuses NaN and infinities (NaN passes every comparison)."""

    def convert(self, value, param, ctx):
        import math

        v = super().convert(value, param, ctx)
        if not math.isfinite(v):
            self.fail(f"{value!r} is not a finite number.", param, ctx)
        return v


class AngleList(click.ParamType):
    """Comma-separated angles in degrees ("0,90,180,270") -> a tuple of numbers, checked when the option is read."""

    name = "DEGREES"

    def __init__(self, integers: bool):
        self.integers = integers

    def convert(self, value, param, ctx):
        if isinstance(value, tuple):
            return value
        parts = [p.strip() for p in str(value).split(",") if p.strip()]
        try:
            nums = [int(p) if self.integers else float(p) for p in parts]
        except ValueError:
            kind = "integers" if self.integers else "numbers"
            self.fail(f"{value!r}: expected comma-separated {kind} of degrees, such as 0,90,180,270", param, ctx)
        if not nums or len(set(nums)) != len(nums) or not all(abs(n) < float("inf") for n in nums):
            self.fail(f"{value!r}: expected one or more distinct finite angles", param, ctx)
        return tuple(nums)


def take(config_class, options: dict) -> dict:
    """Remove from a command's ``options`` those that are fields of the dataclass ``config_class``, and return
    them: options reach their config by name, so each is named once, in its decorator."""
    import dataclasses

    names = {f.name for f in dataclasses.fields(config_class)}
    return {k: options.pop(k) for k in list(options) if k in names}
