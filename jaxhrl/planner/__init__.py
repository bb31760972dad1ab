"""The planner over options: its records (`transitions`), the option runner (`options`), replay
(`replay`), DQN (`dqn`), configs (`config`), the training loop (`training`), held-out evaluation
and the fixed planners (`evaluation`), and episode GIFs (`gif`). May import `env`, `nets`,
`skills` (the frozen skill set), `teachers` and `runs`.
"""
