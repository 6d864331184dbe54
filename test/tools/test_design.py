"""``rfsea design``: the table a designer reads, and its figure."""

from __future__ import annotations

from rfsea_ros.cli.main import main


def test_design_prints_every_case_within_100_columns_and_draws_the_impedance(tmp_path, capsys):
    assert main(["design", "-o", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert max(len(line) for line in lines) <= 100
    table = {
        line.split()[0]: line for line in lines if line.startswith(("motor", "spring", "estim"))
    }
    assert {"motor", "spring", "estimate"} <= set(table)
    # the spring loop leaves about the load's own 27 kg and 200 N s/m (eq. 12 with x_s = 0)
    spring = table["spring"].split()
    assert 20.0 < float(spring[1]) < 35.0 and 170.0 < float(spring[2]) < 230.0
    assert "load_mass x0.7" in out and "spring_stiffness x1.3" in out
    assert (tmp_path / "impedance.png").stat().st_size > 10_000


def test_design_refuses_a_negative_delay_in_one_line(tmp_path, capsys):
    assert main(["design", "-o", str(tmp_path), "--delay", "-1"]) != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--delay" in err[0]
