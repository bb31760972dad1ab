"""Learning for policies: the train state and jitted act/value functions (`agent`), the jitted
PPO, A2C and behaviour-cloning updates with GAE (`learners`), the host rollout collector
(`rollout`) and the collect/update pipeline (`pipeline`). May import `jaxhrl.env` and
`jaxhrl.nets`.
"""
