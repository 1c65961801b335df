"""Models: the multitask CNN, the question encoder, VQA and the navigators."""
