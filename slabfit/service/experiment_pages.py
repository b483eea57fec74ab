"""Pages of the triplet experiment: the observer's session and the experimenter's progress page.

The observer page (Sec. 6.1, 6.3) is one page of plain JavaScript: the
instructions, the practice trials, then blocks with a rest between them;
the reference in the middle and the candidates left and right; keys Q (left)
and P (right), ignored until all three images of the trial are decoded and
on screen; the next trials' images are loaded ahead. Each answer is sent as
it is made and the next trial is shown once the server has it, so closing
the page loses at most the trial on screen, and reopening the link resumes
at the first unanswered trial.
"""

from __future__ import annotations

import html
import json

from slabfit.service.pages import _page, _when

__all__ = ["observer_page", "experimenter_page", "experiments_page"]

INSTRUCTIONS = (
    "In every trial you will see three images of the same object, with the same shape and lighting but made "
    "of different materials. Decide whether the image in the middle looks more similar to the image on the "
    "left or to the one on the right. Press Q for left and P for right. There is no time limit, but most "
    "people answer in two or three seconds; go with your first impression.")

_OBSERVER_STYLE = """
#stage{display:flex;justify-content:center;align-items:center;gap:3vw;margin-top:2em;min-height:40vh}
#stage img{width:27vw;max-width:420px;image-rendering:auto;background:#000}
#stage img.reference{outline:3px solid #999}
body.trial{background:#202020;color:#ddd}.screen{max-width:700px;margin:3em auto;font-size:115%}
#counter{position:fixed;bottom:8px;right:12px;color:#888;font-size:85%}
"""


def observer_page(observer_id: str) -> str:
    oid = json.dumps(observer_id)
    text = json.dumps(INSTRUCTIONS)
    body = f"""<style>{_OBSERVER_STYLE}</style>
<div id='screen' class='screen'></div>
<div id='stage' style='display:none'><img id='left' alt='left'><img id='reference' class='reference'
 alt='reference'><img id='right' alt='right'></div><div id='counter'></div>
<script>
const OBSERVER = {oid};
const api = path => '/api/observe/' + OBSERVER + path;
let state = null, cache = {{}}, current = null, accepting = false, shownAt = 0, shownWall = 0;
const images = {{}};
function image(index) {{
  if (!images[index]) {{ const im = new Image(); im.src = api('/stimuli/' + index + '.png'); images[index] = im; }}
  return images[index];
}}
async function getJSON(path, options) {{
  for (let attempt = 0; ; attempt++) {{
    try {{
      const r = await fetch(api(path), options);
      if (r.ok) return await r.json();
      if (r.status < 500) throw new Error((await r.json()).detail);
    }} catch (e) {{ if (attempt >= 20 || String(e).startsWith('Error:')) throw e; }}
    await new Promise(ok => setTimeout(ok, 500));
  }}
}}
async function trial(position) {{
  if (!(position in cache)) {{
    for (const t of await getJSON('/trials?start=' + position + '&count=50')) cache[t.position] = t;
  }}
  for (let p = position; p < position + 10 && p in cache; p++) {{
    const t = cache[p]; image(t.reference); image(t.left); image(t.right);
  }}
  return cache[position];
}}
function screen(html, then) {{
  document.body.className = '';
  document.getElementById('stage').style.display = 'none';
  const s = document.getElementById('screen'); s.style.display = ''; s.innerHTML = html;
  const go = e => {{ if (e.code === 'Space') {{ e.preventDefault(); window.removeEventListener('keydown', go); then(); }} }};
  if (then) window.addEventListener('keydown', go);
}}
async function show(position) {{
  accepting = false;
  if (position >= state.n_trials) {{
    screen('<h1 id="finished">Thank you!</h1><p>All ' + state.n_trials + ' trials are done. You can close this page.</p>');
    return;
  }}
  const t = await trial(position);
  current = t;
  const ims = [image(t.reference), image(t.left), image(t.right)];
  await Promise.all(ims.map(im => im.decode().catch(() => null)));
  document.getElementById('screen').style.display = 'none';
  document.body.className = 'trial';
  document.getElementById('reference').src = ims[0].src;
  document.getElementById('left').src = ims[1].src;
  document.getElementById('right').src = ims[2].src;
  document.getElementById('stage').style.display = 'flex';
  document.getElementById('counter').textContent = t.kind === 'practice'
    ? 'practice ' + (position + 1) + ' / ' + state.practice_trials
    : 'block ' + (t.block + 1) + ' / ' + state.blocks;
  requestAnimationFrame(() => requestAnimationFrame(() => {{
    shownAt = performance.now(); shownWall = Date.now() / 1000; accepting = true;
  }}));
}}
async function answer(key) {{
  accepting = false;
  const t = current, ms = performance.now() - shownAt;
  const result = await getJSON('/responses', {{method: 'POST', headers: {{'Content-Type': 'application/json'}},
    body: JSON.stringify({{position: t.position, key: key, response_ms: ms, shown_at: shownWall,
                          answered_at: Date.now() / 1000}})}});
  state.next_position = result.next_position;
  const nxt = result.next_position;
  const after = nxt < state.n_trials ? await trial(nxt) : null;
  if (t.kind === 'practice' && (!after || after.kind !== 'practice')) {{
    screen('<h1 id="practice_done">Practice done</h1><p>The experiment starts now, in ' + state.blocks
      + ' blocks of about ' + state.block_size + ' trials with a rest after each.</p><p>Press the space bar to begin.</p>',
      () => show(nxt));
  }} else if (after && t.kind !== 'practice' && after.block !== t.block) {{
    screen('<h1 id="rest">Block ' + (t.block + 1) + ' of ' + state.blocks + ' done</h1><p>Rest as long as you like.'
      + '</p><p>Press the space bar to continue.</p>', () => show(nxt));
  }} else {{ show(nxt); }}
}}
window.addEventListener('keydown', e => {{
  if (!accepting || e.repeat) return;
  const k = e.key.toLowerCase();
  if (k === 'q' || k === 'p') {{ e.preventDefault(); answer(k); }}
}});
(async () => {{
  state = await getJSON('/state');
  if (state.done) {{ show(state.n_trials); return; }}
  if (state.next_position === 0) {{
    screen('<h1 id="instructions">Instructions</h1><p>' + {text} + '</p><p>First, '
      + state.practice_trials + ' practice trials. Press the space bar to start.</p>', () => show(0));
  }} else {{
    screen('<h1 id="welcome_back">Welcome back</h1><p>You have answered ' + state.answered + ' of '
      + state.n_trials + ' trials. Press the space bar to continue where you stopped.</p>',
      () => show(state.next_position));
  }}
}})();
</script>"""
    return _page("slabfit experiment", body)


def experiments_page(lab_name: str, rows: list[dict]) -> str:
    lines = "".join(f"<tr><td><a href='/experiments/{r['id']}'>{html.escape(r['name'] or r['id'])}</a></td>"
                    f"<td>{_when(r['created_at'])}</td><td>{r['n_stimuli']}</td><td>{r['observers']}</td></tr>"
                    for r in rows)
    table = (f"<table><tr><th>experiment</th><th>created</th><th>stimuli</th><th>observers</th></tr>{lines}</table>"
             if rows else "<p class='muted'>No experiments yet (<code>slabfit experiment create</code>).</p>")
    return _page("slabfit experiments", f"<p><a href='/'>&larr; acquisitions</a></p><h1>Experiments "
                                        f"<span class='muted'>· {html.escape(lab_name)}</span></h1>{table}")


def experimenter_page(experiment: dict, observers: list[dict], consistency: dict | None) -> str:
    eid = html.escape(experiment["id"])
    lines = "".join(
        f"<tr><td><a href='{html.escape(o['link'])}'>{html.escape(o['observer_id'][:8])}…</a></td>"
        f"<td>{html.escape(o['group'])} {o['part']}</td><td>{o['answered']} / {o['n_trials']}</td>"
        f"<td><progress max='{o['n_trials']}' value='{o['answered']}'></progress></td>"
        f"<td>{_when(o['started_at'])}</td><td>{_when(o['finished_at'])}</td></tr>" for o in observers)
    total = sum(o["answered"] for o in observers)
    planned = sum(o["n_trials"] for o in observers)
    if consistency:
        cons = (f"<p>Consistency group: {consistency['consistency']:.2%} agreement with the majority over "
                f"{consistency['triplets']} triplets and {consistency['observers']} observers (chance "
                f"{consistency['chance_consistency']:.2%}; chi-squared log10 p = {consistency['log10_p_chi2']:.1f}, "
                f"G-test log10 p = {consistency['log10_p_g']:.1f}).</p>")
    else:
        cons = "<p class='muted'>Consistency: needs two or more observers of the consistency group on shared triplets.</p>"
    return _page(f"slabfit experiment {experiment['name']}", f"""<p><a href='/experiments'>&larr; experiments</a></p>
<h1>{html.escape(experiment['name'] or experiment['id'])}</h1>
<p>{experiment['n_stimuli']} stimuli · {len(observers)} observers · {total} of {planned} answers</p>{cons}
<p>Export: <a href='/api/experiments/{eid}/responses?format=csv'>CSV</a> ·
<a href='/api/experiments/{eid}/responses?format=json'>JSON</a></p>
<table id='observers'><tr><th>observer link</th><th>group</th><th>answers</th><th></th><th>started</th>
<th>finished</th></tr>{lines}</table>""")
