"""Course tooling: generated blocks of the Markdown pages, and README.md's flags table."""

from dataclasses import fields

import pytest

from config import TrainConfig
from course.docs import generated_docs
from course.docs.generated_docs import markers, read_block, replace_block

BEGIN, END = markers("table")


def test_block_between_the_markers_is_replaced_and_the_rest_kept():
    text = f"before\n{BEGIN}\nold table\n{END}\nafter\n"
    replaced = replace_block(text, "table", "new table")
    assert replaced == f"before\n{BEGIN}\nnew table\n{END}\nafter\n"


@pytest.mark.parametrize("text", ["# no markers here\n", f"{BEGIN}\n{END}\n{BEGIN}\n{END}\n",
                                  f"{END}\nx\n{BEGIN}\n"])
def test_a_page_without_exactly_one_pair_of_markers_is_an_error(text):
    with pytest.raises(ValueError, match="exactly one pair"):
        read_block(text, "table")


def test_readme_flags_table_is_generated_from_the_training_config():
    readme = (generated_docs.REPO / "README.md").read_text(encoding="utf-8")
    assert read_block(readme, "flags") == generated_docs.flags_table(), (
        "README.md's flags table is out of date: python -m course.generated_docs")


def test_the_flags_table_gives_each_default_once_from_the_config():
    table = generated_docs.flags_table()
    assert "| `--num_episodes` | `16` |" in table
    assert f"| `--gamma` | `{TrainConfig.gamma}` |" in table
    assert table.count("\n| `--") == len(fields(TrainConfig))
