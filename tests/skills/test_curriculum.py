from jaxhrl.skills.curriculum import Curriculum, CurriculumConfig

SCENES = [["a0", "a1"], ["b0", "b1", "b2"]]


def test_advance_step_back_and_finish_scenes():
    cur = Curriculum(SCENES)
    assert cur.env_id == "a0"
    assert cur.update(0.6) == "advance" and cur.env_id == "a1"  # >= t_up advances
    assert cur.update(0.29) == "step back" and cur.env_id == "a0"  # < t_down steps back
    assert cur.update(0.1) == "stay" and cur.env_id == "a0"  # never below the first level
    cur.update(0.9)
    assert cur.update(0.9) == "scene finished" and cur.env_id == "b0" and cur.finished == [True, False]
    for _ in range(2):
        cur.update(1.0)
    assert cur.update(1.0) == "all scenes finished" and cur.done


def test_attempts_without_progress_move_on_and_reset_per_level():
    cur = Curriculum(SCENES, CurriculumConfig(max_attempts=3))
    cur.update(0.5)
    cur.update(0.5)
    assert cur.attempts == 2
    cur.update(0.7)  # a level change resets the count
    assert cur.attempts == 0 and cur.env_id == "a1"
    cur.update(0.4)
    cur.update(0.4)
    assert cur.update(0.4) == "next scene" and cur.env_id == "b0" and cur.attempts == 0
    for _ in range(3):
        cur.update(0.4)
    assert cur.env_id == "a0"  # wraps around to the unfinished first scene


def test_only_unfinished_scene_restarts_and_state_round_trips():
    cur = Curriculum(SCENES)
    cur.finished = [False, True]
    for _ in range(3):
        cur.update(0.5)
    assert cur.env_id == "a0" and not cur.done
    cur.update(0.8)
    again = Curriculum(SCENES)
    again.load_json(cur.to_json())
    assert (again.scene, again.level, again.attempts, again.finished) == (0, 1, 0, [False, True])


def test_a_saved_state_resumes_with_scenes_appended_since():
    old = Curriculum(SCENES)
    for _ in range(5):
        old.update(1.0)
    assert old.done
    new = Curriculum(SCENES + [["c0", "c1"]])
    new.load_json(old.to_json())
    assert not new.done and new.finished == [True, True, False] and new.env_id == "c0"
    unfinished = Curriculum(SCENES)
    unfinished.update(1.0)  # on a1
    resumed = Curriculum(SCENES + [["c0"]])
    resumed.load_json(unfinished.to_json())
    assert resumed.env_id == "a1" and resumed.finished == [False, False, False]
