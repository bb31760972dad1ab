"""The benchmarks (installed as jaxhrl-bench-*; benchmarks/*.py are thin wrappers). Each ends
with one JSON object of all its figures on its last line. The top layer: may import anything.
"""
