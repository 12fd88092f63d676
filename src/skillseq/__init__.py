"""skillseq: learn object-centric manipulation skills from demonstrations and sequence them into tasks."""

__version__ = "0.1.0"
