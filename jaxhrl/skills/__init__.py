"""The four skills: their training configs (`config`), the policy trainer (`training`, also the
flat baselines' trainer), the curriculum (`curriculum`), the bot imitation expert (`expert`),
held-out evaluation (`evaluation`), the commanded-goal benchmark inside test levels
(`commanded`) and the frozen skill set the planner runs (`frozen`: networks and parameters only,
no optimiser). May import `env`, `nets`, `rl` and `runs`.
"""
