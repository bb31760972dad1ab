"""Training fps of the main job with and without the LLM teacher (jaxhrl-bench-teacher-fps). The code is in jaxhrl/benchmarks/teacher_fps.py."""

from jaxhrl.benchmarks.teacher_fps import main

if __name__ == "__main__":
    main()
