"""Training loops over the scenario: one `Run` (train.py) for every learner, the skills'
pretraining (pretrain.py) and the greedy evaluation (evaluate.py)."""
