"""Composition: the kbarena CLI, launch, node shells, configs."""
