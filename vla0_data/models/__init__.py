"""Model-side helpers: the Qwen2.5-VL processor without torchvision, tiny models for tests."""
