"""The command line's help: a description and the version, the commands of a bare robocosim, every
flag's default and unit, old flag names kept."""

from __future__ import annotations

import pytest

from orchestration.cli.main import build_parser, main


def test_help_is_a_description_with_version_and_commands(capsys):
    parser = build_parser()
    text = parser.format_help()
    assert "``" not in text and "robocosim COMMAND --help" in text
    for name, sub in parser.subcommands.items():
        assert sub.description, name  # every command says what it does above its flags
        assert sub.description in " ".join(sub.format_help().split())
    with pytest.raises(SystemExit) as ended:
        main(["--version"])
    assert ended.value.code == 0
    from orchestration import __version__

    assert capsys.readouterr().out.strip() == f"robocosim {__version__}"


def test_a_bare_robocosim_prints_usage_and_commands_status_2(capsys):
    assert main([]) == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: robocosim")
    for name in ("run", "adaptive", "reference", "build", "inspect", "export-ssp", "study"):
        assert f"    {name}" in err


def test_flags_state_their_defaults_and_units():
    subs = build_parser().subcommands
    helps = {
        (name, s): a.help
        for name, p in subs.items()
        for a in p._actions
        for s in a.option_strings + ([a.dest] if not a.option_strings else [])
    }
    assert "(default: default)" in helps["run", "--preset"]
    assert "s," in helps["run", "--timeout"] and "default: no limit" in helps["run", "--timeout"]
    assert "default 1" in helps["run", "--rate"]
    assert helps["inspect", "files"]  # the positional says what it takes
    assert ("build", "--fmu-dir") in helps  # like run, adaptive and study
    assert "--output-dir" not in subs["build"].format_help()


def test_build_has_one_name_for_its_folder(capsys):
    from orchestration.cli.main import main

    assert main(["build", "--output-dir", "x"]) == 2  # the old name is gone, not hidden
    assert "--output-dir" in capsys.readouterr().err


def test_versions_come_from_the_dist_info_as_importlib_metadata_says(tmp_path, monkeypatch):
    import importlib.metadata
    import sys

    from orchestration import installed_version

    for name in ("robocosim", "pythonfmu", "fmpy", "numpy"):
        assert installed_version(name) == importlib.metadata.version(name), name
    assert installed_version("no-such-distribution-here") is None
    # the first folder on the path wins, as for importlib.metadata; its own name's spelling
    info = tmp_path / "PythonFMU-9.9.9.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: pythonfmu\nVersion: 9.9.9\n\n")
    monkeypatch.setattr(sys, "path", [str(tmp_path), *sys.path])
    assert installed_version("pythonfmu") == "9.9.9" == importlib.metadata.version("pythonfmu")
