"""JSON-lines results: appending after an interrupt, reading back whole lines only."""

from sahorizon.evaluation.jobs import append_jsonl, iter_jsonl, read_jsonl


def test_read_jsonl_missing_file_is_empty(tmp_path):
    assert read_jsonl(tmp_path / "none.jsonl") == []


def test_append_after_cut_line_keeps_new_row_whole(tmp_path):
    path = tmp_path / "results.jsonl"
    append_jsonl(path, {"seed": 1})
    with path.open("a") as fh:
        fh.write('{"seed": 2, "succ')  # an interrupt cut this line off
    append_jsonl(path, {"seed": 3})
    assert read_jsonl(path) == [{"seed": 1}, {"seed": 3}]
    assert [n for n, _ in iter_jsonl(path)] == [1, 3]  # line numbers of the file, for errors


def test_blank_lines_are_skipped(tmp_path):
    path = tmp_path / "results.jsonl"
    path.write_text('{"a": 1}\n\n{"a": 2}\n')
    assert read_jsonl(path) == [{"a": 1}, {"a": 2}]
