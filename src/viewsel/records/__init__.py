"""Typed artifacts: one class per file of an op folder, its format checked where it is read."""
