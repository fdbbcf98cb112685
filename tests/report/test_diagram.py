import pytest
from PIL import Image

from gendrive.report.diagram import HEIGHT, WIDTH, main


def test_diagram_is_written_with_the_canvas_aspect(tmp_path):
    out = tmp_path / "img" / "system.png"
    main([str(out)])
    with Image.open(out) as image:
        width, height = image.size
    assert width >= 1000
    assert abs(width / height - WIDTH / HEIGHT) < 0.01


def test_diagram_command_needs_an_output_path_and_help_writes_nothing(capsys, tmp_path, monkeypatch):
    with pytest.raises(SystemExit) as exit_info:
        main([])
    assert exit_info.value.code == 2 and "usage: python -m gendrive.report.diagram" in capsys.readouterr().err
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exit_info:
        main(["--help"])
    assert exit_info.value.code == 0 and "example:" in capsys.readouterr().out
    assert list(tmp_path.iterdir()) == []
