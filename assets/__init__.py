"""The hand + object model, the scenarios, the sweep specs and the lessons: package data
(``importlib.resources``), so that an installed blindgrasp finds them from any folder."""
