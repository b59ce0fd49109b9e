"""gnc_sym.errors: the exact one-line messages a user sees, and the classes callers catch.

The expected strings are typed here as the house rule states them (COMMON "Bad input": the
parameter named, the rule, the value given), not built from the module.
"""
import pytest

from gnc_sym import errors as E


def test_parameter_error_names_the_parameter_the_rule_and_the_value():
    e = E.ParameterError("T", "must be > 0", -1)
    assert str(e) == "parameter 'T': must be > 0 (got -1)"
    assert (e.name, e.rule, e.value) == ("T", "must be > 0", -1)


def test_parameter_error_without_a_value_has_no_got_part():
    assert str(E.ParameterError("out", "folder must exist")) == "parameter 'out': folder must exist"
    assert E.ParameterError("out", "folder must exist").value is None


@pytest.mark.parametrize("value, shown", [(0, "0"), (0.0, "0.0"), ("", "''"), (False, "False"),
                                          ("abc", "'abc'"), ([1, 2], "[1, 2]")])
def test_a_falsy_or_text_value_is_shown_by_its_repr(value, shown):
    # a value that is falsy (0, '', False) is still a value given: it is shown
    assert str(E.ParameterError("K", "must be nonzero", value)) == \
        f"parameter 'K': must be nonzero (got {shown})"


@pytest.mark.parametrize("cls, bases", [
    (E.ParameterError, (E.GncError, ValueError)),
    (E.DesignError, (E.GncError, ValueError)),
    (E.SimulationError, (E.GncError, RuntimeError)),
    (E.OutputExistsError, (E.GncError, FileExistsError)),
    (E.ModelError, (E.GncError, ValueError)),
])
def test_every_error_is_a_gnc_error_and_the_builtin_callers_catch(cls, bases):
    assert all(issubclass(cls, b) for b in bases)
    assert issubclass(E.GncError, Exception)


def test_output_exists_cli_message_speaks_of_the_flag():
    e = E.OutputExistsError("file 'a.csv' exists; pass force=True to overwrite it")
    assert str(e) == "file 'a.csv' exists; pass force=True to overwrite it"
    assert e.cli_message() == "file 'a.csv' exists; use --force to overwrite it"
    # a message without the Python keyword is left as it is
    assert E.OutputExistsError("output 'x' is a folder, not a file").cli_message() == \
        "output 'x' is a folder, not a file"


def test_the_cli_prints_a_parameter_error_as_one_line_and_exits_2(capsys):
    from gnc_sym import cli

    assert cli.main(["solve", "--problem", "1", "--set", "nonexistent_name=1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "parameter 'nonexistent_name'" in err[0]
    assert "Traceback" not in err[0]
