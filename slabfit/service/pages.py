"""The technicians' web pages: sign in with a key, upload, watch the fit, read the report.

Plain HTML with a few lines of JavaScript (the job page polls the job's
status); no external assets, so the pages work on a closed lab network.
Everything shown that came from a user is escaped.
"""

from __future__ import annotations

import html
import time

__all__ = ["sign_in_page", "home_page", "job_page", "error_page"]

_STYLE = """
body{font-family:system-ui,sans-serif;max-width:1000px;margin:2em auto;padding:0 1em;color:#222}
h1{font-size:1.5em}table{border-collapse:collapse;width:100%}
td,th{border-bottom:1px solid #ddd;padding:4px 8px;text-align:left;font-size:92%}
form.card{border:1px solid #ccc;border-radius:6px;padding:1em;margin:1em 0;background:#fafafa}
label{display:block;margin:.4em 0}.error{color:#a00}.muted{color:#777}
progress{width:140px}code{background:#f2f2f2;padding:0 3px}
"""


def _page(title: str, body: str) -> str:
    return (f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
            f"<meta name='viewport' content='width=device-width, initial-scale=1'>"
            f"<title>{html.escape(title)}</title><style>{_STYLE}</style></head><body>{body}</body></html>")


def _when(seconds: float | None) -> str:
    return "" if seconds is None else time.strftime("%Y-%m-%d %H:%M", time.localtime(seconds))


def _number(x: float | None, digits: int = 3) -> str:
    return "" if x is None else f"{x:.{digits}f}"


def sign_in_page(message: str = "") -> str:
    error = f"<p class='error'>{html.escape(message)}</p>" if message else ""
    return _page("slabfit: sign in", f"""<h1>slabfit</h1>{error}
<form class='card' method='post' action='/sign-in'>
<label>Your lab's API key <input type='password' name='api_key' id='api_key' size='50' required></label>
<button type='submit' id='sign_in'>Sign in</button></form>
<p class='muted'>Keys are made by the administrator with <code>slabfit keys create LAB</code>.</p>""")


def home_page(lab_name: str, rows: list[dict], default_families: str, message: str = "") -> str:
    """Upload form and the lab's past acquisitions (shape class, C-bar^2, D_C)."""
    error = f"<p class='error' id='upload_error'>{html.escape(message)}</p>" if message else ""
    lines = []
    for r in rows:
        job = (f"<a href='/jobs/{r['job_id']}'>{html.escape(r['job_state'])}</a>" if r.get("job_id")
               else html.escape(r["status"]))
        reason = f"<br><span class='error'>{html.escape(r['reason'])}</span>" if r.get("reason") else ""
        lines.append(f"<tr><td>{_when(r['created_at'])}</td><td>{html.escape(r['original_name'])}{reason}</td>"
                     f"<td>{html.escape(r['photo_format'])}</td><td>{job}</td>"
                     f"<td>{html.escape(r.get('shape_class') or '')}</td>"
                     f"<td><code>{html.escape(r.get('best_phase') or '')}</code></td>"
                     f"<td>{_number(r.get('C2'))}</td><td>{_number(r.get('D_C'))}</td></tr>")
    table = ("<table id='acquisitions'><tr><th>uploaded</th><th>photo</th><th>format</th><th>fit</th>"
             "<th>shape</th><th>best phase</th><th>C&#772;&sup2;</th><th>D<sub>C</sub></th></tr>"
             + "".join(lines) + "</table>") if lines else "<p class='muted'>No acquisitions yet.</p>"
    return _page("slabfit", f"""<form method='post' action='/sign-out' style='float:right;margin-top:1em'>
<button>Sign out</button></form><p style='float:right;margin:1.3em 1em'><a href='/experiments'>Experiments</a></p>
<h1>slabfit <span class='muted'>· {html.escape(lab_name)}</span></h1>{error}
<form class='card' method='post' action='/upload' enctype='multipart/form-data'>
<label>Photo (RAW, or a posterised PNG/TIFF) <input type='file' name='photo' id='photo' required></label>
<label>Sidecar (<code>photo.json</code>) <input type='file' name='sidecar' id='sidecar' accept='.json' required></label>
<label>Families <input name='families' value='{html.escape(default_families)}' size='30'>
<span class='muted'>auto, or e.g. hg,vmf,vmf+hg</span></label>
<label><input type='checkbox' name='fit_medium' value='true'> fit sigma_s and sigma_a too</label>
<label><input type='checkbox' name='posterior' value='true' checked> sample the posterior (intervals)</label>
<button type='submit' id='upload'>Upload and fit</button></form>
<h2>Acquisitions</h2>{table}""")


def job_page(job_id: str, acquisition_name: str) -> str:
    """Live progress of one job; links the report when it is done."""
    jid = html.escape(job_id)
    return _page(f"slabfit: {acquisition_name}", f"""<p><a href='/'>&larr; all acquisitions</a></p>
<h1>Fit of {html.escape(acquisition_name)}</h1>
<p>State: <b id='state'>…</b> <span class='muted' id='stage'></span> <span class='muted' id='elapsed'></span></p>
<p id='message' class='muted'></p><p id='error' class='error'></p>
<div id='done' style='display:none'><p id='summary'></p>
<p><a id='report_link' href='/jobs/{jid}/report'>Open the report</a> ·
<a href='/api/jobs/{jid}/result'>result JSON</a></p>
<iframe id='report_frame' title='report' style='width:100%;height:1400px;border:1px solid #ddd'></iframe></div>
<script>
const fmt = x => (x === null || x === undefined) ? '' : Number(x).toFixed(4);
async function poll() {{
  let job;
  try {{ job = await (await fetch('/api/jobs/{jid}', {{credentials: 'same-origin'}})).json(); }}
  catch (e) {{ setTimeout(poll, 2000); return; }}
  document.getElementById('state').textContent = job.state;
  document.getElementById('stage').textContent = (job.stage !== job.state ? job.stage : '')
    + (job.attempts > 1 ? ' (attempt ' + job.attempts + ')' : '');
  document.getElementById('message').textContent = job.message !== job.state ? job.message : '';
  if (job.started_at) {{
    const end = job.finished_at || Date.now() / 1000;
    document.getElementById('elapsed').textContent = Math.round(end - job.started_at) + ' s';
  }}
  if (job.state === 'done') {{
    const a = job.acquisition;
    document.getElementById('summary').textContent = 'Best fit ' + a.best_phase + ', shape ' + a.shape_class
      + ', C\u0304\u00b2 ' + fmt(a.C2) + ', D_C ' + fmt(a.D_C);
    document.getElementById('report_link').style.display = job.has_report ? '' : 'none';
    if (job.has_report) document.getElementById('report_frame').src = '/jobs/{jid}/report';
    else document.getElementById('report_frame').style.display = 'none';
    document.getElementById('done').style.display = '';
  }} else if (job.state === 'failed') {{
    document.getElementById('error').textContent = job.error;
  }} else {{ setTimeout(poll, 1000); }}
}}
poll();
</script>""")


def error_page(status: int, message: str) -> str:
    return _page(f"slabfit: error {status}", f"<p><a href='/'>&larr; back</a></p><h1>Error {status}</h1>"
                                             f"<p class='error'>{html.escape(message)}</p>")
