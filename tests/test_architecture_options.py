"""A user's architecture takes its own hyperparameters from the protocol (``options``)."""

from __future__ import annotations

from pathlib import Path

import pytest

import wmaudit.examples as examples
from wmaudit.protocol import ProtocolError, parse_protocol

BYO = Path(examples.__path__[0]) / "byo-puck.toml"
MEDIUM = 'medium = { architecture = "wmaudit.examples.byo:predictor", width = 64, layers = 1 }'


def _with(medium: str) -> bytes:
    text = BYO.read_text()
    assert MEDIUM in text
    return text.replace(MEDIUM, medium).encode()


def test_options_are_read_in_order_as_declared_scalars() -> None:
    p = parse_protocol(_with('medium = { architecture = "wmaudit.examples.byo:predictor", width = 64, layers = 1, '
                             'options = { activation = "relu", dropout = 0.1, blocks = 2, gated = true } }'), BYO)
    assert p.trained("medium").options == (("activation", "relu"), ("dropout", 0.1), ("blocks", 2), ("gated", True))
    assert p.trained("full").options == ()


@pytest.mark.parametrize(("medium", "words"), [
    ('medium = { architecture = "residual-mlp", width = 64, layers = 1, options = { dropout = 0.1 } }',
     "only a user's architecture (module:object) takes options"),
    ('medium = { architecture = "wmaudit.examples.byo:predictor", width = 64, layers = 1, options = { a = [1, 2] } }',
     "an option is a string, an integer, a finite number or a boolean"),
    ('medium = { architecture = "wmaudit.examples.byo:predictor", width = 64, layers = 1, options = { a = nan } }',
     "models.medium.options['a']: must be finite"),
])
def test_bad_options_are_one_line_naming_the_field(medium: str, words: str) -> None:
    with pytest.raises(ProtocolError) as err:
        parse_protocol(_with(medium), BYO)
    assert words in str(err.value) and "\n" not in str(err.value)


def test_the_spec_carries_options_to_the_architecture_and_round_trips() -> None:
    pytest.importorskip("torch")
    from torch import nn

    from wmaudit.models.predictors import PredictorSpec, build_predictor
    from wmaudit.errors import ArgumentError

    spec = PredictorSpec(architecture="wmaudit.examples.byo:predictor", width=8, layers=1, action_dim=3, latent_dim=4,
                         options={"activation": "relu"})
    module = build_predictor(spec)
    assert any(isinstance(m, nn.ReLU) for m in module.modules())
    assert not any(isinstance(m, nn.GELU) for m in module.modules())
    assert PredictorSpec.from_dict(spec.to_dict()) == spec
    plain = PredictorSpec(architecture="residual-mlp", width=8, layers=1, action_dim=3, latent_dim=4)
    assert "options" not in plain.to_dict()  # checkpoints without options keep their bytes
    with pytest.raises(ArgumentError, match="only a user's architecture takes options"):
        PredictorSpec(architecture="residual-mlp", width=8, layers=1, action_dim=3, latent_dim=4, options={"x": 1})
