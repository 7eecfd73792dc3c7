"""A user's own controller on the command line (docs/extending.md): ``--controller module:factory``
finds ``module.py`` in the current folder as ``python -m`` does; whatever goes wrong in the
user's module (import, factory call, return value, the controller as it runs) is one line naming
the factory, the cause and the line of the user's file, exit status 2; an installed package's
entry point makes its registered controller a name of every command."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest

from cli_helpers import entry_point, error_line, run_main

PD_MODULE = textwrap.dedent("""\
    from atlas_balance.controllers import Command


    class PD:
        name = "user-pd"

        def __init__(self, params):
            self.params = params

        def reset(self, t0, q, qd, dt):
            pass

        def __call__(self, t, q, qd):
            return Command(0.0, 0.0, 0.0, 100.0, 10.0)


    def factory(params):
        return PD(params)


    class NeedsGains:
        def __init__(self, params, gains):
            pass


    def boom(params):
        raise RuntimeError("boom in the factory")


    def not_a_controller(params):
        return 42


    NUMBER = 3.0


    class OldReset(PD):
        def reset(self, t0, q, qd):
            pass


    class FailsLater(PD):
        def __call__(self, t, q, qd):
            if t > 0.05:
                raise ValueError("fails at t > 0.05")
            return super().__call__(t, q, qd)


    def fails_later(params):
        return FailsLater(params)
    """)


def _line_of(text: str, needle: str) -> int:
    return next(i for i, line in enumerate(text.splitlines(), 1) if needle in line)


@pytest.fixture
def user_folder(tmp_path, monkeypatch):
    """A folder holding the user's ``userpd.py``; the import path, the imported modules and the
    command line's record of user files are restored after the test."""
    from atlas_balance.cli import common

    (tmp_path / "userpd.py").write_text(PD_MODULE)
    monkeypatch.setattr(sys, "path", list(sys.path))
    monkeypatch.setattr(common, "USER_MODULE_FILES", {}, raising=False)
    before = set(sys.modules)
    yield tmp_path
    for name in set(sys.modules) - before:
        if name.startswith(("userpd", "broken_user", "ep_")):
            del sys.modules[name]


def test_the_installed_script_imports_a_module_of_the_current_folder(tmp_path):
    """What a user types after `pip install`, in the folder holding mypd.py, no PYTHONPATH."""
    (tmp_path / "userpd.py").write_text(PD_MODULE)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    r = subprocess.run([*entry_point(), "simulate", "--controller", "userpd:factory", "--duration", "0.2", "--json"],
                       capture_output=True, text=True, cwd=tmp_path, env=env, timeout=300)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["controller"] == "user-pd"


def test_a_module_of_the_current_folder_in_process(user_folder):
    assert str(user_folder) not in sys.path
    r = run_main("simulate", "--controller", "userpd:factory", "--duration", "0.2", "--json", cwd=user_folder)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["controller"] == "user-pd"


@pytest.mark.parametrize("attr, words", [
    ("NeedsGains", ["'userpd:NeedsGains'", "calling it with the params failed", "TypeError", "gains"]),
    ("boom", ["'userpd:boom'", "RuntimeError: boom in the factory", "userpd.py:{boom}"]),
    ("not_a_controller", ["'userpd:not_a_controller'", "not a controller", "42", "reset"]),
    ("NUMBER", ["'userpd:NUMBER'", "float", "not a callable"]),
    ("OldReset", ["'userpd:OldReset'", "reset(t0, q, qd)", "reset(t0, q, qd, dt)"]),
    ("missing", ["'userpd:missing'", "has no 'missing'", "userpd.py"]),
])
def test_a_failing_factory_is_one_line_naming_it_and_the_cause(user_folder, attr, words):
    boom = _line_of(PD_MODULE, 'raise RuntimeError("boom')
    r = run_main("simulate", "--controller", f"userpd:{attr}", "--duration", "0.2", cwd=user_folder)
    error_line(r, *(w.format(boom=boom) for w in words))


def test_a_module_that_does_not_import_is_one_line(user_folder):
    (user_folder / "broken_user.py").write_text("import numpy\n\ndef f(params):\n    return (\n")
    error_line(run_main("simulate", "--controller", "broken_user:f", cwd=user_folder),
               "'broken_user:f'", "importing 'broken_user' failed", "SyntaxError", "line 4")
    error_line(run_main("simulate", "--controller", "no_such_user_module:f", cwd=user_folder),
               "no module 'no_such_user_module' in the current folder", str(user_folder))


def test_a_controller_failing_as_it_runs_is_one_line_with_the_users_line(user_folder):
    line = _line_of(PD_MODULE, 'raise ValueError("fails at')
    error_line(run_main("simulate", "--controller", "userpd:fails_later", "--duration", "0.2", cwd=user_folder),
               "'userpd:fails_later'", "ValueError: fails at t > 0.05", f"userpd.py:{line}")


def test_an_unknown_name_points_to_module_factory():
    error_line(run_main("simulate", "--controller", "userpd"), "unknown controller 'userpd'", "module:factory")


def test_tune_refuses_an_import_path_naming_what_it_can_tune():
    line = error_line(run_main("tune", "--controller", "userpd:factory"), "cannot be tuned", "module:factory")
    assert "sliding-pd" in line and "oscillation" not in line  # the tunable ones, not every name


@pytest.mark.parametrize("cmd", ["simulate", "compare", "roa", "atlas"])
def test_help_says_what_the_factory_is(cmd):
    r = run_main(cmd, "--help")
    text = " ".join(r.stdout.split())
    assert "module:factory" in text and "module:Factory" not in text
    assert "factory(params) returns a controller object" in text and "current folder" in text


def test_the_library_refuses_a_controller_whose_methods_do_not_take_the_interfaces_arguments(seed_params):
    import atlas_balance as ab
    from atlas_balance.controllers import Command, ControllerInterfaceError

    class OldCall:
        def reset(self, t0, q, qd, dt):
            pass

        def __call__(self, t, q):
            return Command(0.0, 0.0, 0.0, 0.0, 0.0)

    class Flexible:
        def reset(self, *args):
            pass

        def __call__(self, t, q, qd, extra=None):
            return Command(0.0, 0.0, 0.0, 0.0, 0.0)

    with pytest.raises(ControllerInterfaceError, match=r"__call__\(t, q\) cannot be called as __call__\(t, q, qd\)"):
        ab.simulate(seed_params, OldCall(), (0.01, 0, 0, 0), 0.1)
    assert ab.simulate(seed_params, Flexible(), (0.01, 0, 0, 0), 0.1).status in ("unsettled", "fell")


EP_MODULE = textwrap.dedent("""\
    from dataclasses import dataclass

    from atlas_balance.controllers import Command, ControllerSpec, register
    from atlas_balance.controllers.base import gain


    @dataclass(frozen=True)
    class EpGains:
        ep_gain: float = gain(1.0, "N m/rad", "lean feedback")


    class EpController:
        name = "ep-feedback"

        def __init__(self, params, gains=None, gravity=None):
            self.gains = gains or EpGains()

        def reset(self, t0, q, qd, dt):
            pass

        def __call__(self, t, q, qd):
            return Command(-self.gains.ep_gain * q[0], 0.0, 0.0, 0.0, 0.0)

        def describe(self):
            return {"controller": self.name, "gains": {"ep_gain": self.gains.ep_gain}}


    register(ControllerSpec("ep-feedback", EpController, EpGains, "an entry point's controller"))
    """)


@pytest.fixture
def entry_points(user_folder, monkeypatch):
    """Installed entry points of the group atlas_balance.controllers: ``set(**{name: value})``,
    with a fresh registry that loads them."""
    import importlib.metadata as md

    from atlas_balance.controllers import registry

    (user_folder / "ep_feedback.py").write_text(EP_MODULE)
    monkeypatch.syspath_prepend(str(user_folder))
    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))
    monkeypatch.setattr(registry, "_ENTRY_POINTS_LOADED", False)

    def set_points(**points):
        eps = [md.EntryPoint(name=k, value=v, group=registry.ENTRY_POINT_GROUP) for k, v in points.items()]
        monkeypatch.setattr(md, "entry_points", lambda group=None, **kw: [e for e in eps if e.group == group])

    return set_points


def test_an_entry_point_makes_its_controller_a_name_with_gain_flags(entry_points):
    entry_points(**{"ep-feedback": "ep_feedback"})
    r = run_main("simulate", "--controller", "ep-feedback", "--ep-gain", "2.5", "--duration", "0.2", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["controller"] == "ep-feedback" and out["gains"] == {"ep_gain": 2.5}


def test_a_broken_entry_point_is_one_warning_line_and_the_command_runs(entry_points):
    entry_points(**{"gone": "no_such_plugin_module"})
    r = run_main("simulate", "--duration", "0.2", "--json")
    assert r.returncode == 0, r.stderr
    warned = [line for line in r.stderr.splitlines() if "warning" in line.lower()]
    assert len(warned) == 1 and warned[0].startswith("atlas-balance: warning: the controller entry point gone"), r.stderr
    assert "no_such_plugin_module" in warned[0] and "Traceback" not in r.stderr


@pytest.mark.parametrize("given, words", [
    ("userpd.py:factory", ["give the module's name, not a file: userpd:factory"]),
    ("sub/userpd.py:factory", ["give the module's name, not a file: userpd:factory"]),
    ("nopkg.mod:factory", ["no module 'nopkg' in the current folder"]),
])
def test_a_file_name_or_a_missing_package_is_named_as_such(user_folder, given, words):
    error_line(run_main("simulate", "--controller", given, cwd=user_folder), *words)


def test_a_name_or_a_class_given_as_a_controller_says_how_to_build_one(seed_params):
    import atlas_balance as ab
    from atlas_balance.controllers import ControllerInterfaceError, SlidingModePD

    with pytest.raises(ControllerInterfaceError, match=r"is a name.*make_controller\('sliding-pd', params\)"):
        ab.simulate(seed_params, "sliding-pd", (0.01, 0, 0, 0), 0.1)
    with pytest.raises(ControllerInterfaceError, match=r"SlidingModePD is a class.*SlidingModePD\(params\)"):
        ab.simulate(seed_params, SlidingModePD, (0.01, 0, 0, 0), 0.1)
