"""The environments: BabyAI/MiniGrid levels and everything that reads or steps them on the host.

Owns the mission vocabulary (`vocab`), the 48-choice goal grammar (`grammar`), env construction
and observations (`envs`, `vecenv`, `fast_obs`, `fast_reset`), the JaxHRL skill levels
(`levels`), goal verifiers (`verifiers`), reachability (`reachability`: one flood fill) and the
fast BabyAI bot with its wall-clock guard (`bot`). Pure host code (numpy, minigrid); imports
nothing else from jaxhrl.
"""
