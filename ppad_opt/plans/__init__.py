"""The plans file: its format (`format`), parts (`parts`), validation against a cache
(`validation`, `bounds`) and imports of other planners' plans (`importer`, `vad`).
"""
