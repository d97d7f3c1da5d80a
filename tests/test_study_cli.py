"""The study command's verb registry and the study file's rules."""

import pytest

from rrc_rrs_pin.study import VERBS, StudyError, Verb, load_study, main, register


def test_a_registered_verb_gets_the_common_options_and_runs(tmp_path, capsys):
    """A new study joins the command with one register() call and receives --config/--out/--workers."""
    seen = {}

    def run(args):
        seen.update(vars(args))
        return [args.out / "gains.json"]

    register(Verb("gains-test", "a verb added by another study", run, lambda p: p.add_argument("--kp", type=float)))
    try:
        assert main(["gains-test", "--config", "g.toml", "--out", str(tmp_path), "--workers", "0", "--kp", "400"]) == 0
    finally:
        del VERBS["gains-test"]
    assert seen["kp"] == 400.0 and seen["workers"] == 0 and str(seen["config"]) == "g.toml"
    assert capsys.readouterr().out == f"wrote {tmp_path / 'gains.json'}\n"


@pytest.mark.parametrize(
    "text, message",
    [
        ("[study.bounds]\nl2l = [0.1, 0.2]\n", "unknown key 'l2l'; did you mean"),
        ("[study]\nmethod = \"sobol\"\n[study.bounds]\nb1 = [0.1, 0.2]\n", "'method' must be 'lhs' or 'grid'"),
        ("[study.bounds]\nb1 = [0.1, 0.2]\n[study.tied]\nb1 = \"b2\"\n", "'b1' is a design variable"),
        ("[study.bounds]\nb1 = [0.1, 0.2]\n[optimize]\nobjective = \"peak_tau4\"\n", "did you mean 'peak_tau'?"),
        ("[run]\nsample = 3\n", "did you mean 'samples'?"),
    ],
)
def test_study_file_errors_name_the_key_and_the_rule(tmp_path, text, message):
    """Each broken rule is a StudyError (a ParameterError) whose one line names the file, the key and the fix."""
    (path := tmp_path / "s.toml").write_text(text)
    with pytest.raises(ValueError) as error:
        load_study(path)
    assert message in str(error.value) and str(path) in str(error.value)


def test_sweep_without_study_table_says_what_is_missing(tmp_path, capsys):
    """`sweep` on a file with no [study] table: one line pointing at the shipped example, exit 2."""
    path = tmp_path / "s.toml"
    path.write_text("[run]\nsamples = 101\n")
    assert main(["sweep", "--config", str(path), "--out", str(tmp_path / "o"), "--workers", "0"]) == 2
    assert "needs a [study] table" in capsys.readouterr().err
    assert issubclass(StudyError, ValueError)


@pytest.mark.parametrize("verb", ["workspace", "sweep", "optimize"])
def test_shipped_example_study_loads_with_the_tables_its_verb_needs(verb):
    """rrc_rrs_pin/configs/studies/<verb>.toml parses, and holds [study] / [optimize] where its verb needs them."""
    from pathlib import Path

    study = load_study(Path(__file__).resolve().parents[1] / "rrc_rrs_pin" / "configs" / "studies" / f"{verb}.toml")
    if verb != "workspace":
        study.require("study", verb)
    if verb == "optimize":
        study.require("optimize", verb)
        assert study.optimize.objective_text == "peak_tau2"


def test_without_the_study_extra_the_command_says_what_to_install():
    """With scipy unimportable (as without the study extra), the command is one line and exit 2, no traceback."""
    import subprocess
    import sys

    code = (
        "import runpy, sys; sys.modules['scipy'] = None; sys.argv = ['study', 'workspace'];"
        "runpy.run_module('rrc_rrs_pin.study', run_name='__main__')"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "pip install 'rrc_rrs_pin[study]'" in lines[0] and "scipy" in lines[0]
