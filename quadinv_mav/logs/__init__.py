"""Telemetry logs: the tlog writer and reader, ULog reading, replay, summary, export.

See README.md in this folder.
"""
