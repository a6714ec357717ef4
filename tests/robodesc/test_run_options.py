"""``--num_threads`` and ``--progress`` parse, default and encode the same on every command that has them."""

from __future__ import annotations

import contextlib
import io

import draccus
import pytest

from robodesc.annotate import AnnotateConfig
from robodesc.evaluate import EvalConfig
from robodesc.run_options import RunOptions
from robodesc.study_config import ComparisonConfig, GeneralizationConfig
from robodesc.study_failures import FailureStudyConfig
from robodesc.train_config import TrainConfig

# Each command's config with the flags it needs besides the run options.
REQUIRED = {
    EvalConfig: ["--checkpoint=ckpt", "--dataset.root=data"],
    TrainConfig: ["--dataset.root=data"],
    AnnotateConfig: ["--checkpoint=ckpt", "--dataset.root=data"],
    ComparisonConfig: ["--train.root=a", "--val.root=b", "--test.root=c"],
    GeneralizationConfig: ["--checkpoint=comparison.json", "--sets.lighting.root=d"],
    FailureStudyConfig: ["--checkpoint=comparison.json", "--set.root=d"],
}


@pytest.mark.parametrize("config", list(REQUIRED), ids=lambda c: c.__name__)
def test_run_option_flags(config):
    default = draccus.parse(config, args=REQUIRED[config])
    assert isinstance(default, RunOptions) and (default.num_threads, default.progress) == (1, True)
    cfg = draccus.parse(config, args=[*REQUIRED[config], "--num_threads=3", "--progress=false"])
    assert (cfg.num_threads, cfg.progress) == (3, False)
    encoded = draccus.encode(cfg)
    assert (encoded["num_threads"], encoded["progress"]) == (3, False)
    assert draccus.decode(config, encoded) == cfg
    help_text = io.StringIO()
    with contextlib.redirect_stdout(help_text), pytest.raises(SystemExit):
        draccus.parse(config, args=["--help"])
    assert "--num_threads int" in help_text.getvalue() and "--progress bool" in help_text.getvalue()


def test_run_options_are_keyword_only_and_checked():
    dataset = draccus.parse(EvalConfig, args=REQUIRED[EvalConfig]).dataset
    with pytest.raises(ValueError, match="num_threads"):
        EvalConfig(checkpoint="ckpt", dataset=dataset, num_threads=0)
    cfg = EvalConfig("ckpt", dataset, progress=False)  # the config's own fields stay positional
    assert (cfg.checkpoint, cfg.num_threads, cfg.progress) == ("ckpt", 1, False)
