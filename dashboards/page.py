"""The report's HTML page: its sections, tables and links, from the report's data.

The page needs no network: its figures are PNG files beside it and its style is inline.
Every text that comes from a store (experiment name, tag values, labels) is escaped with
:func:`html.escape`; a table cell holds HTML only where this module built it (a link).
"""

from __future__ import annotations

import html
from collections.abc import Collection
from pathlib import Path
from typing import Any

import pandas as pd

from dashboards.data import Pareto, ReportData, hacking_line
from dashboards.figures import (
    BOX_PLOTS,
    FIGURES,
    IMPORTANCES,
    LEARNING_CURVES,
    PARALLEL_COORDINATES,
    PARETO,
    TERMINAL_STATES,
    TRAJECTORY,
)
from lander.vocabulary import TAG_INIT, TAG_PRETRAIN, TAG_SEED
from studies.pareto import RUN_ID, TABLE_TITLE, column_label
from studies.stores import mask_url
from studies.validation import HEADERS, ValidationTable, table_cells, table_heading, table_note

WORKFLOW_QUERY = "workflowType=machine_learning"
"""MLflow 3 opens links in its GenAI view (no runs shown) unless the query asks for this."""
STYLE = (
    "body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em}"
    "img{max-width:100%;border:1px solid #ddd}table{border-collapse:collapse;"
    "font-size:13px}td,th{border:1px solid #ccc;padding:3px 6px;text-align:right}"
    "p.hacking{font-weight:bold}"
)
#: Figure stem -> its section's title (with the thesis figure it reproduces).
FIGURE_TITLES = {
    LEARNING_CURVES: "Learning curves (Figure 4.7)",
    PARALLEL_COORDINATES: "Parallel coordinates (Figures 4.3/4.4)",
    IMPORTANCES: "Parameter importances",
    TERMINAL_STATES: "Terminal states (Figure 4.11)",
    BOX_PLOTS: "Box plots per configuration (Figure 5.8)",
    TRAJECTORY: "Example trajectory (Figures 4.12/4.13)",
    PARETO: "Pareto front",
}
#: The captions that do not depend on the data (the others: :func:`caption`).
FIXED_CAPTIONS = {
    PARALLEL_COORDINATES: "Each line is a trial; the colour is its loss (dark: low).",
    IMPORTANCES: "Optuna's fANOVA importance of each searched parameter.",
    BOX_PLOTS: "Fuel and terminal xy-position over the test episodes of each configuration.",
    TRAJECTORY: "Position, velocity and commanded thrust of one greedy test episode.",
}


def experiment_url(ui_url: str, experiment_id: str) -> str:
    """The experiment's page in the MLflow UI (classic view)."""
    return f"{ui_url}/#/experiments/{experiment_id}?{WORKFLOW_QUERY}"


def run_url(ui_url: str, experiment_id: str, run_id: str) -> str:
    """A run's page in the MLflow UI (classic view)."""
    return f"{ui_url}/#/experiments/{experiment_id}/runs/{run_id}?{WORKFLOW_QUERY}"


def link(url: str, text: str) -> str:
    """An ``<a>`` element, URL and text escaped."""
    return f'<a href="{html.escape(url)}">{html.escape(text)}</a>'


def table_html(frame: pd.DataFrame, index: bool = False, html_columns: Collection[str] = ()) -> str:
    """``frame`` as an HTML table: text escaped except in ``html_columns`` (built here)."""
    shown = frame.copy()
    for col in shown.columns:
        if col not in html_columns and not pd.api.types.is_numeric_dtype(shown[col]):
            shown[col] = shown[col].map(lambda v: html.escape(v) if isinstance(v, str) else v)
    shown.columns = [html.escape(str(c)) for c in shown.columns]
    if index:
        shown.index = [html.escape(str(i)) for i in shown.index]
        name = frame.index.name
        shown.index.name = None if name is None else html.escape(str(name))
    return shown.to_html(index=index, escape=False, float_format=lambda x: f"{x:.3f}")


def section(anchor: str, title: str, parts: list[str]) -> str:
    """A ``<section>`` with an ``<h2>`` title, around HTML ``parts``."""
    return f'<section id="{anchor}"><h2>{html.escape(title)}</h2>{"".join(parts)}</section>'


def figure_section(name: str, png: Path, title: str, caption: str) -> str:
    """A figure's section: its PNG (beside the page), title and caption."""
    image = f'<img src="{html.escape(png.name)}" alt="{html.escape(title)}">'
    return section(name, title, [image, f"<p>{html.escape(caption)}</p>"])


def caption(name: str, data: ReportData) -> str:
    """The caption of figure ``name``: what it shows of ``data``."""
    if name == LEARNING_CURVES:
        ranked = "mean xy-position" if data.grid else "loss"
        return f"Best {data.noun}s by {ranked}; the band is one standard deviation across seeds."
    if name == TERMINAL_STATES:
        best = next(iter(data.tests))
        episodes = len(data.tests[best])
        return f"{episodes} test episodes of the best configuration ({best}), all seeds."
    if name == PARETO and data.pareto is not None:
        front, frame = data.pareto.front, data.pareto.frame
        labels = ", ".join(column_label(o) for o in data.pareto.objectives)
        return f"{len(front)} of {len(frame)} runs are non-dominated over {labels} (all minimised)."
    return FIXED_CAPTIONS[name]


def summary_text(data: ReportData) -> str:
    """What the experiment holds, in one line: its trials, or its grid's cells."""
    if data.grid:
        tags = [r.data.tags for r in data.seeds]
        p, i, s = ({t[tag] for t in tags} for tag in (TAG_PRETRAIN, TAG_INIT, TAG_SEED))
        return (
            f"EQLM grid: {len(data.seeds)} finished cells (pretraining run, initialisation, "
            f"seed) over {len(p)} pretraining runs x {len(i)} initialisations x {len(s)} seeds; "
            f"{len(data.configs)} (pretrain, init) pairs"
        )
    if data.population:
        return f"Population: {len(data.configs)} finished members, {len(data.seeds)} seed runs"
    return f"Study: {len(data.configs)} complete trials, {len(data.seeds)} seed runs"


def pareto_section(pareto: Pareto, experiment_id: str, ui_url: str) -> str:
    """The front's table, each row linked to its own run."""
    table = pareto.table.copy()
    # Each row links to its own run: the id is the row's, after the table's sorting.
    table[RUN_ID] = [link(run_url(ui_url, experiment_id, r), r[:8]) for r in table[RUN_ID]]
    first = column_label(pareto.objectives[0])
    return section(
        "pareto_table",
        TABLE_TITLE,
        [
            table_html(table, html_columns=(RUN_ID,)),
            f"<p>The same table as `lander pareto --experiment ...`: {len(pareto.front)} "
            f"runs, sorted by {html.escape(first)}.</p>",
        ],
    )


def _hacking_p(line: str) -> str:
    return f'<p class="hacking">{html.escape(line)}</p>'


def config_tables_section(data: ReportData, ui_url: str) -> str:
    """Every configuration's mean test statistics, then each tabulated configuration's
    Table 4.4; each table ends with its reward-hacking line."""
    from lander.stats import terminal_table, terminal_table_markdown

    rows = []
    column = data.noun.capitalize()
    for config in data.configs:
        if data.grid:
            head: dict[str, Any] = {"Pre. Run": config.key[0], "Init. Run": config.key[1]}
        elif config.parent_run:
            url = run_url(ui_url, data.experiment_id, config.parent_run)
            head = {column: link(url, config.label)}
        else:
            head = {column: html.escape(config.label)}
        head["Seeds"] = len(config.runs)
        means = data.means.loc[config.label]
        rows.append({**head, **{column_label(c): means[c] for c in data.means.columns}})
    all_runs = [r for c in data.configs for r in c.runs]
    every = pd.concat(list(data.tests.values()), ignore_index=True) if data.tests else None
    summary_line = hacking_line(every, all_runs)
    if data.tests and len(data.tests) < len(data.configs):
        summary_line += f" (test episodes of the {len(data.tests)} configurations tabulated below)"
    parts = [
        f"<h3>All configurations</h3><p>Mean over each {data.noun}'s seeds of the per-seed "
        "test statistics (Table 4.4 statistics per run).</p>",
        table_html(pd.DataFrame(rows), html_columns=(column,)),
        _hacking_p(summary_line),
    ]
    for label, episodes in data.tests.items():
        config = next(c for c in data.configs if c.label == label)
        lines = terminal_table_markdown(episodes).splitlines()[-2:]
        parts += [
            f"<h3>{html.escape(label)}: {len(episodes)} test episodes over "
            f"{len(config.runs)} seeds</h3>",
            table_html(terminal_table(episodes), index=True),
            f"<p>{html.escape(lines[0])}</p>",
            _hacking_p(lines[1]),
        ]
    return section("test_tables", "Test tables", parts)


def validation_section(tables: list[ValidationTable], experiment_id: str, ui_url: str) -> str:
    """Each held-out validation's table (``lander validate``): a trial links to its trial
    run, a held-out loss to its validation run."""
    parts = []
    for table in tables:
        rows = []
        for row in table.rows:
            cells = [html.escape(c) for c in table_cells(row)]
            if row.trial_run:
                cells[1] = link(run_url(ui_url, experiment_id, row.trial_run), cells[1])
            if row.validation_run:
                cells[4] = link(run_url(ui_url, experiment_id, row.validation_run), cells[4])
            rows.append(dict(zip(HEADERS, cells, strict=True)))
        parts += [
            f"<p>{html.escape(table_heading(table))}</p>",
            table_html(pd.DataFrame(rows, columns=list(HEADERS)), html_columns=HEADERS),
            f"<p>{html.escape(table_note(table))}</p>",
        ]
    return section("validation", "Held-out validation", parts)


def render_page(data: ReportData, figures: dict[str, Path], ui_url: str) -> str:
    """The whole page: a summary line, then one section per figure and table present.

    Args:
        figures: the PNG of each figure drawn, by stem (see
            :func:`dashboards.figures.write_figures`).
        ui_url: the MLflow UI the links point to.
    """
    sections = [
        figure_section(name, figures[name], FIGURE_TITLES[name], caption(name, data))
        for name in FIGURES
        if name in figures
    ]
    if data.pareto is not None:
        sections.append(pareto_section(data.pareto, data.experiment_id, ui_url))
    if len(data.means.columns):
        sections.append(config_tables_section(data, ui_url))
    if data.validations:
        sections.append(validation_section(data.validations, data.experiment_id, ui_url))
    experiment = html.escape(data.experiment)
    ui = link(experiment_url(ui_url, data.experiment_id), "MLflow UI")
    return (
        "<!DOCTYPE html><html><head><meta charset='utf-8'>"
        f"<title>Report: {experiment}</title><style>{STYLE}</style></head><body>"
        f"<h1>Experiment {experiment}</h1>"
        f'<p id="summary">{html.escape(summary_text(data))}; tracking store '
        f"{html.escape(mask_url(data.tracking_uri))}; {ui}</p>"
        + "\n".join(sections)
        + "</body></html>"
    )


__all__ = [
    "FIGURE_TITLES",
    "FIXED_CAPTIONS",
    "WORKFLOW_QUERY",
    "caption",
    "config_tables_section",
    "experiment_url",
    "figure_section",
    "link",
    "pareto_section",
    "render_page",
    "run_url",
    "section",
    "summary_text",
    "table_html",
    "validation_section",
]
