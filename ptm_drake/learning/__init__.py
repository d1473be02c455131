"""Learning for IRPA: expansion features, training data and the Classification LSTM.

See docs/learning.md for the features, labels and model we chose.
"""
