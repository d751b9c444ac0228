"""Generated tables between two marker lines of a hand-written markdown page."""

import pytest

from sb3_pg.experiments.markdown import replace_between_markers

BEGIN, END = "<!-- table -->", "<!-- end of the table -->"


def test_only_the_part_between_the_markers_is_replaced(tmp_path):
    page = tmp_path / "page.md"
    page.write_text(f"# Title\n\nhand-written\n{BEGIN}\n| old |\n|---|\n{END}\nmore prose\n")
    replace_between_markers(page, BEGIN, END, "| new |\n|---|\n| 1 |")
    assert page.read_text() == f"# Title\n\nhand-written\n{BEGIN}\n| new |\n|---|\n| 1 |\n{END}\nmore prose\n"
    # Twice the same: the page does not grow
    replace_between_markers(page, BEGIN, END, "| new |\n|---|\n| 1 |\n")
    assert page.read_text().count("| new |") == 1 and page.read_text().endswith(f"{END}\nmore prose\n")


@pytest.mark.parametrize("text, message", [
    (f"prose\n{BEGIN}\n| old |\n", "holds it 0 times"),
    (f"{BEGIN}\n{END}\n{BEGIN}\n{END}\n", "holds it 2 times"),
    (f"{END}\n| old |\n{BEGIN}\n", "comes before"),
])
def test_a_missing_repeated_or_reversed_marker_is_refused_and_the_page_kept(tmp_path, text, message):
    page = tmp_path / "page.md"
    page.write_text(text)
    with pytest.raises(ValueError, match=message):
        replace_between_markers(page, BEGIN, END, "| new |")
    assert page.read_text() == text
