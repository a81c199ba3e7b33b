"""Team policies: the scripted baseline, rollouts with action noise, and the learners."""
