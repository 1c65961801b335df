"""Expert demonstrations: target viewpoints (best view) and shortest action sequences."""
