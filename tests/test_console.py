"""The CLI's guard: signals that reach us wrapped by a compiled call still exit cleanly."""

import signal

import pytest
import typer

from skyform.cli.console import Interrupted, run_guarded


def _app(exc: BaseException) -> typer.Typer:
    app = typer.Typer()

    @app.command()
    def go() -> None:
        raise exc

    @app.command()
    def other() -> None:  # two commands: typer then expects the command's name
        pass

    return app


def _wrapped(signum: int) -> SystemError:
    # what numba raises when our handler interrupts its unpickling of a cached function
    try:
        try:
            raise Interrupted(signum)
        except Interrupted as inner:
            raise SystemError(
                "CPUDispatcher(...) returned a result with an exception set"
            ) from inner
    except SystemError as outer:
        return outer


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_wrapped_in_a_system_error_exits_like_the_signal(signum, capsys):
    with pytest.raises(SystemExit) as ex:
        run_guarded(_app(_wrapped(signum)), ["go"], ())
    assert ex.value.code == 128 + signum
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "nothing half-written" in err


def test_any_other_system_error_is_not_swallowed():
    with pytest.raises(SystemError, match="something else"):
        run_guarded(_app(SystemError("something else")), ["go"], ())
