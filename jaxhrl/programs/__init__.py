"""The command-line programs (installed as jaxhrl-skills, jaxhrl-flat, jaxhrl-planner,
jaxhrl-eval-skill, jaxhrl-eval-planner; train/*.py are thin wrappers). The top layer: may
import anything.
"""
