"""The one table format every benchmark prints: Markdown, so that docs/benchmarks.md takes it as it is and
`python -m benchmarks --json` reads it back (`parse`)."""


def markdown(columns, rows):
    """A Markdown table of `rows` (sequences, one cell per column; floats as they were formatted by the caller)."""
    lines = ['| ' + ' | '.join(columns) + ' |', '|' + '---|' * len(columns)]
    lines += ['| ' + ' | '.join(str(cell) for cell in row) + ' |' for row in rows]
    return '\n'.join(lines)


def parse(text):
    """Every Markdown table in `text`: [{'columns': [...], 'rows': [[cell, ...], ...]}], cells as text."""
    tables, block = [], []
    for line in [*text.splitlines(), '']:
        if line.startswith('|'):
            block.append([cell.strip() for cell in line.strip().strip('|').split('|')])
            continue
        if len(block) >= 2 and set(''.join(block[1])) <= set('-: '):
            tables.append({'columns': block[0], 'rows': [row for row in block[2:] if len(row) == len(block[0])]})
        block = []
    return tables
