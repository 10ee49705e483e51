import numpy as np
import pytest

from howwhy.sims.bottle import openbottle as ob


def test_sentences_match_the_corpus_description():
    sentences = ob.load_sentences()
    assert len(sentences) == 65
    counts = {}
    for s in sentences:
        counts[s] = counts.get(s, 0) + 1
    assert len(counts) == 8 and max(counts.values()) == 29


def test_unknown_action_names_the_line(tmp_path):
    path = tmp_path / "bad.txt"
    path.write_text("approach grasp pull\napproach fly\n")
    with pytest.raises(ob.OpenBottleDataError, match=r"bad.txt:2: unknown action 'fly'"):
        ob.load_sentences(path)


def test_one_reader_for_every_sentence_file(tmp_path):
    path = tmp_path / "c.txt"
    path.write_text("a b\n\n# comment\nb 'c'\n")
    with pytest.raises(ob.OpenBottleDataError, match=r"c\.txt:4: \"'c'\" cannot be an action"):
        ob.read_sentences(path)
    path.write_text("\n# nothing\n")
    with pytest.raises(ob.OpenBottleDataError, match="no sentences"):
        ob.read_sentences(path)
    path.write_text("a b  # trailing comment\nb a\n")
    assert ob.read_sentences(path) == [("a", "b"), ("b", "a")]
    with pytest.raises(ob.OpenBottleDataError, match=r"c.txt:1: unknown action 'a'"):
        ob.read_sentences(path, actions=("b",))
    assert ob.load_sentences() == ob.read_sentences(
        ob.DATA_DIR / "sentences_labeled.txt", ob.ACTIONS
    )


def test_glove_windows_shapes_and_labels():
    windows = ob.load_all_glove_windows()
    total = sum(len(w) for w in windows.values())
    assert 500 < total < 700  # README: about 580 action instances
    pinch = windows["pinch"]
    assert pinch.pre.shape == pinch.post.shape == (len(pinch), ob.POSE_WIDTH + ob.FORCE_WIDTH)
    assert {ob.GLOVE_LABELS[i] for i in pinch.next_action} <= set(ob.GLOVE_LABELS)
    assert ob.GLOVE_LABELS[int(np.bincount(pinch.next_action).argmax())] == "twist"


def test_missing_and_malformed_glove_files(tmp_path):
    with pytest.raises(ob.OpenBottleDataError, match="missing"):
        ob.load_glove_windows("pinch", data_dir=tmp_path)
    (tmp_path / "glove_windows").mkdir()
    (tmp_path / "glove_windows" / "pinch_windows.mat").write_bytes(b"not matlab")
    with pytest.raises(ob.OpenBottleDataError, match="not a readable MATLAB file"):
        ob.load_glove_windows("pinch", data_dir=tmp_path)
    with pytest.raises(ob.OpenBottleDataError, match="no glove windows for 'fly'"):
        ob.load_glove_windows("fly")


def test_robot_runs_are_segmented_by_action():
    runs = ob.load_robot_runs()
    assert len(runs) == 9 and {r.bottle for r in runs} == {"64", "68", "69"}
    assert 60_000 < sum(len(r.labels) for r in runs) < 90_000
    segments = runs[0].segments()
    assert segments[0].action == "approach"
    assert sum(s.stop - s.start for s in segments) == len(runs[0].labels)
    assert all(a.action != b.action for a, b in zip(segments, segments[1:], strict=False))
    post = segments[1].post_condition()
    assert post.shape == (4,)
    np.testing.assert_allclose(post[1:], segments[1].force[-10:].mean(axis=0))


def test_robot_run_with_wrong_columns_names_the_line(tmp_path):
    path = tmp_path / "bottle1_1_success.csv"
    path.write_text("1,2,3,4,5,6,7,8,9,approach\n1,2,3\n")
    with pytest.raises(ob.OpenBottleDataError, match=r"success.csv:2: 3 columns"):
        ob.load_robot_run(path)
