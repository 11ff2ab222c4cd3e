"""Optimal control problem transcription: collocation schemes, NLP assembly and solve."""
