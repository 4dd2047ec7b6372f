"""Seed chapter 9: hybrid two-stage ILC on the 6-DOF FANUC arm (spec ../shared/spec/06-ilc.md §1.3,
§5.4, §7, §9, §10.2, §12.2).
"""
