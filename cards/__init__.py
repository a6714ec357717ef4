"""Dataset and model cards, rendered from the artifacts they describe."""
