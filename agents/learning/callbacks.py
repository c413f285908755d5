"""Training callbacks: team metrics from the VecEnv adapter's ``episode_team`` infos."""

from __future__ import annotations

from stable_baselines3.common.callbacks import BaseCallback

__all__ = ["TeamMetricsCallback"]


class TeamMetricsCallback(BaseCallback):
    """Logs each finished team episode's ``coverage``, ``mines_found``, ``steps`` and
    ``steps_to_90`` (``team/...``, averaged over the episodes of a logging interval;
    ``team/reached_90`` is the fraction that reached 90 % coverage).

    ``MultiAgentVecEnv`` puts ``episode_team`` in the info of each copy's first slot only, so each
    episode is counted once.
    """

    def __init__(self, verbose: int = 0):
        super().__init__(verbose)
        self.n_episodes = 0  # team episodes seen so far

    def _on_step(self) -> bool:
        for info in self.locals.get("infos", ()):
            team = info.get("episode_team")
            if team is None:
                continue
            self.n_episodes += 1
            for key in ("coverage", "mines_found", "steps"):
                if team.get(key) is not None:
                    self.logger.record_mean(f"team/{key}", float(team[key]))
            reached = team.get("steps_to_90") is not None
            self.logger.record_mean("team/reached_90", float(reached))
            if reached:
                self.logger.record_mean("team/steps_to_90", float(team["steps_to_90"]))
        return True
