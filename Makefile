# SeqAdjust developer targets. The two README commands need no make: ./scripts/run-sample.sh and
# ./scripts/run-tests.sh.
PY := /usr/bin/python3

.PHONY: test test-engine test-qgis package sample bench styles clean

test:
	./scripts/run-tests.sh

test-engine:
	QT_QPA_PLATFORM=offscreen $(PY) -m pytest -p no:cacheprovider tests/engine_tests

test-qgis:
	QT_QPA_PLATFORM=offscreen $(PY) -m pytest -p no:cacheprovider tests/qgis_tests

package:
	$(PY) scripts/package.py

sample:
	./scripts/run-sample.sh

bench:
	$(PY) benchmarks/bench_engine.py

styles:
	$(PY) scripts/make_styles.py

clean:
	rm -rf dist out .pytest_cache
	find . -name __pycache__ -type d -prune -exec rm -rf {} +
