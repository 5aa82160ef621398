# The two commands of the README. Both set everything up first (idempotent).
.PHONY: setup demo test bench

setup:
	./scripts/setup.sh

demo: setup
	./scripts/demo.sh

test: setup
	./scripts/test.sh

bench: setup
	.venv/bin/python bench/read_formats.py
