"""surg-envs reproduce krupa-fig7: rows, stage times, table and files (short schedule; the CLI runs the full one)."""

import json

from surg_envs.app.reproductions import REPRODUCTIONS, krupa_fig7

FAST = dict(gain=1.0, w_max=(0.01, 0.1, 0.1, 0.2), phi_probe_s=1.0, probe_s=1.0, dwell_s=0.3, close_delay_s=0.2)


def test_reproduction_rows_stage_times_and_files(tmp_path):
    assert REPRODUCTIONS["krupa-fig7"] == "surg_envs.app.reproductions.krupa_fig7"
    result = krupa_fig7.run(episodes=1, seed=1, progress=False, horizon_s=30.0, policy_kwargs=FAST)
    rows = {(r["condition"], r["policy"]): r for r in result["rows"]}
    staged = rows[("nominal", "visual_servo_staged")]
    assert staged["aggregate"]["clamp_success"]["mean"] == 1.0
    st = staged["stage_times_s"]
    assert list(st) == list(krupa_fig7.STAGES)
    assert all(a < b for a, b in zip(list(st.values()), list(st.values())[1:]))
    assert st["phi"] >= 1.0 - 1e-6  # the omega_z probe lasts phi_probe_s before phase 1
    assert ("nominal", "visual_servo_direct") in rows and (krupa_fig7.PHI_FIRST, "visual_servo_direct") in rows
    assert result["env_id"] == "SurgEnvs/VesselClamping-v1"  # the newest clamping id by default
    table = krupa_fig7.markdown_table(result)
    assert "| nominal | visual_servo_staged |" in table and "Stage entry times" in table
    assert "| nominal | visual_servo_staged | 1 | " in table  # one row per initial configuration
    paths = krupa_fig7.write(result, str(tmp_path))
    data = json.loads((tmp_path / "krupa_fig7.json").read_text())
    assert data["rows"][0]["stage_times_s"] == st
    assert (tmp_path / "krupa_fig7.png").stat().st_size > 10_000 and set(paths) == {"json", "table", "figure"}


def test_robustness_conditions_are_env_or_policy_overrides():
    conds = krupa_fig7.robustness_conditions()
    assert set(conds) >= {"pixel noise 1 px", "spot dropouts 5 %", "fovy calibration error +5 deg",
                          "depth unknown (d_hat = 0.3 m, no estimator)"}
    assert conds["depth unknown (d_hat = 0.3 m, no estimator)"][1]["depth_estimator"] == "constant"
