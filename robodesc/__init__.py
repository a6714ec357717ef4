"""The captioner: data, models, training, evaluation, description."""
