"""`make fuzz`: the Hypothesis properties within a time budget, and what each of them tried.

A pytest plugin (`-p fuzz_budget`, with tests/ on PYTHONPATH). MTD_FUZZ_BUDGET
seconds are shared among the property tests in the order they run: each gets an
equal part of what is left, so one that finishes early leaves its time to the
next. Once a test's part is spent, its next example stops the property there
(`BudgetSpent`), and the summary says so (cut short, examples run). A test
that has failed is never cut: its shrinking and the replay of the failure run
to the end. Nor is one that has run fewer than MIN_RUN examples. The summary
has one line per property: the examples run, the failing ones among them
(shrinking included), the seconds and the outcome.
"""

import os
import time

import pytest
from _pytest.outcomes import Exit
from hypothesis.errors import StopTest, UnsatisfiedAssumption

#: Examples a property runs whatever its share: the draws cut short still cost time, and on a busy host the last
#: properties' shares were spent before they started (0 examples run, and "passed").
MIN_RUN = 50
_RESULTS = []


class BudgetSpent(Exit):
    """A property's share is spent: Hypothesis stops at once, as for `pytest.exit()` (no shrinking, replay or save),
    and this plugin turns it into the end of a passing test.

    Passing the remaining examples without running them made the property draw less for an example than it had
    for the same choices before, which Hypothesis rightly calls a flaky strategy (a property that draws inside
    its body, from `st.data()`, failed that way at its first cut).
    """

_STATE = {'left': None, 'tests': 0}


def pytest_collection_finish(session):
    _STATE['tests'] = sum(1 for item in session.items if _is_property(item))
    _STATE['left'] = float(os.environ.get('MTD_FUZZ_BUDGET', '1800'))


def _is_property(item):
    return hasattr(getattr(item, 'obj', None), 'hypothesis')


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_call(item):
    if not _is_property(item):
        yield
        return
    share = _STATE['left'] / max(_STATE['tests'], 1)
    started = time.monotonic()
    result = {'test': item.name, 'run': 0, 'failing': 0, 'cut': False, 'share': share, 'outcome': 'passed'}
    hypothesis = item.obj.hypothesis
    inner = hypothesis.inner_test

    def budgeted(*args, **kwargs):
        if time.monotonic() - started > share and result['run'] >= MIN_RUN and not result['failing']:
            result['cut'] = True
            raise BudgetSpent(f'{item.name}: its share of the fuzz budget is spent')
        result['run'] += 1
        try:
            return inner(*args, **kwargs)
        except (StopTest, UnsatisfiedAssumption):    # Hypothesis's own control flow: a draw ran out, not a failure
            raise
        except BaseException:
            result['failing'] += 1
            raise

    hypothesis.inner_test = budgeted
    try:
        outcome = yield
    finally:
        hypothesis.inner_test = inner
        result['seconds'] = time.monotonic() - started
        _STATE['left'] = max(_STATE['left'] - result['seconds'], 0.0)
        _STATE['tests'] -= 1
        _RESULTS.append(result)
    if outcome.excinfo is not None and issubclass(outcome.excinfo[0], BudgetSpent):
        outcome.force_result(None)
    elif outcome.excinfo is not None:
        result['outcome'] = 'FAILED'


def pytest_terminal_summary(terminalreporter):
    if not _RESULTS:
        return
    write = terminalreporter.write_line
    write('')
    write(f'fuzz: {len(_RESULTS)} properties, budget {os.environ.get("MTD_FUZZ_BUDGET", "1800")} s, '
          f'profile {os.environ.get("HYPOTHESIS_PROFILE", "bounded")}')
    write(f'{"property":<72} {"run":>6} {"failing":>7} {"seconds":>8} {"share s":>8}  outcome')
    for r in _RESULTS:
        cut = ', cut short: its share was spent' if r['cut'] else ''
        write(f'{r["test"][:72]:<72} {r["run"]:>6} {r["failing"]:>7} {r["seconds"]:>8.1f} {r["share"]:>8.0f}  '
              f'{r["outcome"]}{cut}')
    write(f'{"all":<72} {sum(r["run"] for r in _RESULTS):>6} {sum(r["failing"] for r in _RESULTS):>7} '
          f'{sum(r["seconds"] for r in _RESULTS):>8.1f}')
