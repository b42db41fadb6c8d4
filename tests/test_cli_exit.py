"""The CLI process's exit: the cyclic collector does not run over every loaded object in finalisation."""

import subprocess
import sys
import textwrap

_PROBE = textwrap.dedent("""
    import atexit, gc, sys
    atexit.register(lambda: print("frozen at exit:", gc.get_freeze_count() > 0))   # runs after the CLI's
    from fgcal.cli.main import main
    sys.argv = ["fgcal", "--version"]
    code = main() if sys.argv[1:] and "{how}" == "process" else main(["--version"])
    """)


def _run(how: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", _PROBE.format(how=how)], capture_output=True, text=True,
                          timeout=60)


def test_the_command_line_process_freezes_its_objects_after_the_other_exit_handlers():
    p = _run("process")
    assert p.returncode == 0, p.stderr
    assert "frozen at exit: True" in p.stdout
    assert p.stdout.index("fgcal") < p.stdout.index("frozen at exit")     # the version line was printed first


def test_an_in_process_call_with_arguments_leaves_the_collector_alone():
    p = _run("call")
    assert p.returncode == 0, p.stderr
    assert "frozen at exit: False" in p.stdout
