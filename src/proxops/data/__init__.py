"""Data files shipped with proxops (the default target model)."""
