import importlib
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPTS = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]


def test_every_command_has_a_console_script():
    assert set(SCRIPTS) == {
        "robodesc-record",
        "robodesc-validate",
        "robodesc-push",
        "robodesc-train",
        "robodesc-evaluate",
        "robodesc-describe",
        "robodesc-annotate",
    }


@pytest.mark.parametrize("name", sorted(SCRIPTS))
def test_a_console_script_is_the_python_m_commands_main_and_answers_help(name, capsys):
    module_name, _, attr = SCRIPTS[name].partition(":")
    module = importlib.import_module(module_name)
    main = getattr(module, attr)
    source = Path(module.__file__).read_text()
    assert 'if __name__ == "__main__":' in source and "sys.exit(main())" in source  # python -m works too
    with pytest.raises(SystemExit) as e:
        main(["--help"])
    assert e.value.code == 0 and "--" in capsys.readouterr().out
