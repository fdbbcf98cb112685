from typer.testing import CliRunner

from gendrive.cli.main import app
from gendrive.data.shards import write_shard
from gendrive.report.worst_cases import worst_scenario_ids
from gendrive.testing import AgentSpec, make_scenario, straight_road


def test_eval_render_worst_writes_a_gif_of_the_lowest_scoring_scenario_only(tmp_path):
    road = straight_road()
    scenarios = [
        make_scenario(road, [AgentSpec(x=10, speed=10)], future_steps=60, scenario_id="good"),
        make_scenario(road, [AgentSpec(x=10, speed=12), AgentSpec(x=25, speed=0)], future_steps=60, scenario_id="bad"),
    ]
    data = tmp_path / "ds"
    data.mkdir()
    write_shard(data / "shard-00000.arrow", scenarios)
    out = tmp_path / "out"
    args = ["eval", "--data", str(data), "--planner", "constant_velocity", "--tracker", "lqr", "--out", str(out)]
    result = CliRunner().invoke(app, [*args, "--render-worst", "1"])
    assert result.exit_code == 0, result.output
    assert worst_scenario_ids(out / "scenarios.csv", 2) == ["bad", "good"]  # the rear-end into a stopped car
    gifs = list((out / "worst").iterdir())
    assert [p.name for p in gifs] == ["bad.gif"]
    assert gifs[0].read_bytes()[:6] == b"GIF89a"


def test_worst_scenario_ids_skip_failed_rows_and_break_ties_by_id(tmp_path):
    table = tmp_path / "scenarios.csv"
    table.write_text("scenario_id,score,error\nb,0.5,\na,0.5,\nc,,ValueError: no future\nd,0.9,\n")
    assert worst_scenario_ids(table, 3) == ["a", "b", "d"]
