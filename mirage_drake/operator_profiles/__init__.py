"""Shipped operator profiles (YAML files of ``OperatorProfile``), loaded by name with
``mirage_drake.operator_model.LoadOperatorProfile``."""
