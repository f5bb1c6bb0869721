"""Reproductions of published figures: each sets up the paper's conditions and reports what the simulation does."""

REPRODUCTIONS = {"krupa-fig3": "surg_envs.reproductions.krupa_fig3"}
