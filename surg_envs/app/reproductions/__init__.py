"""Reproductions of published figures: each sets up the paper's conditions and reports what the simulation does.

Each module has ``run_cli(episodes, seed, robustness, progress)``, ``write(result, out_dir)`` (figure, markdown
table, JSON) and ``markdown_table(result)``.
"""

REPRODUCTIONS = {
    "krupa-fig3": "surg_envs.app.reproductions.krupa_fig3",
    "krupa-fig7": "surg_envs.app.reproductions.krupa_fig7",
    "duindam-fig3": "surg_envs.app.reproductions.duindam_fig3",
    "duindam-fig4": "surg_envs.app.reproductions.duindam_fig4",
    "heart-comparison": "surg_envs.app.reproductions.heart_comparison",
    "cleaning-suction": "surg_envs.app.reproductions.cleaning_suction",
    "heart-recordings": "surg_envs.app.reproductions.heart_recordings",
}
