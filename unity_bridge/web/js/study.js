// Study mode: the page drives the study_web node (dandelion.ros.study_web_node), which runs the same
// protocol code and logs as `python -m dandelion.study run`. The experimenter starts a participant; the
// participant answers each trial with one of the twelve pattern buttons. The node's status is latched, so
// a reload or a reconnection shows the session where it is.
export const PATTERNS = ['SF', 'SB', 'SR', 'SL', 'EF', 'EB', 'ER', 'EL', 'RF', 'RB', 'RR', 'RL'];

export class StudyPanel {
  constructor(root, send) {
    this.send = send;             // (command object) -> published on /dandelion/study/command
    this.root = root;
    root.innerHTML = `
      <input id="study-participant" data-testid="study-participant" placeholder="participant id" size="10">
      <input id="study-seed" data-testid="study-seed" placeholder="seed (optional)" size="10">
      <label><input type="checkbox" id="study-demo" checked> demonstration</label>
      <button data-testid="study-start" id="study-start">start</button>
      <div id="study-prompt" data-testid="study-prompt"></div>
      <div id="study-answers"></div>
      <button data-testid="study-next" id="study-next">next (demo)</button>
      <button data-testid="study-replay" id="study-replay">replay</button>
      <button data-testid="study-quit" id="study-quit">quit (resumable)</button>
      <pre id="study-lines" data-testid="study-lines"></pre>`;
    const answers = root.querySelector('#study-answers');
    for (const p of PATTERNS) {
      const b = document.createElement('button');
      b.textContent = p;
      b.dataset.testid = `study-answer-${p}`;
      b.onclick = () => this.answer(p);
      answers.appendChild(b);
    }
    root.querySelector('#study-start').onclick = () => {
      const seed = root.querySelector('#study-seed').value.trim();
      this.send({ op: 'start', participant: root.querySelector('#study-participant').value.trim(),
                  seed: seed === '' ? null : Number(seed), demo: root.querySelector('#study-demo').checked });
    };
    root.querySelector('#study-next').onclick = () => this.answer('');
    root.querySelector('#study-replay').onclick = () => this.answer('r');
    root.querySelector('#study-quit').onclick = () => this.answer('q');
    this.status = null;
  }

  answer(text) {
    if (this.status && this.status.waiting) this.send({ op: 'answer', text });
  }

  onStatus(s) {
    this.status = s;
    this.root.querySelector('#study-prompt').textContent = s.running
      ? `${s.participant}: ${s.waiting ? s.prompt : 'playing...'}` : (s.participant ? `${s.participant}: not running` : '');
    this.root.querySelector('#study-lines').textContent = s.lines.join('\n');
    for (const b of this.root.querySelectorAll('button[data-testid^="study-answer-"], #study-next, #study-replay, #study-quit')) {
      b.disabled = !s.waiting;
    }
  }
}
