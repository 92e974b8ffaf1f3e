"""``kbarena bench twin`` reports the firmware robots beside the Python model."""
import json

from deploy.cli import main


def test_twin_bench_reports_rtf_firmware(capsys):
    assert main(["bench", "twin", "--counts", "4", "--seconds", "1", "--warmup", "0", "--scenario", "spread",
                 "--no-render", "--batch-sizes", ""]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out["rtf_firmware"]) == {"4"} and out["rtf_firmware"]["4"] > 0
    assert "4" in out["rtf_realistic"] and out["cpu_rtf"]["rtf_firmware"]["4"] > 0
