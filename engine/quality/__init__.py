"""Quality control: observation statistics, data snooping, variance components, cross-validation."""
