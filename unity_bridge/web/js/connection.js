// The page's rosbridge connection (roslibjs) to the bridge that served it, with auto-reconnect.
// The websocket URL is this page's host and port; a ?token= in the page's URL is passed on, so the bridge's
// token and allow-lists apply to the page exactly as to any other client.
import * as ROSLIB from 'roslib';
import { PAGE_OPTIONS } from './page_options.js';

export const RECONNECT_S = 1.0;

export function bridgeUrl(loc = window.location, token = PAGE_OPTIONS.token) {
  const scheme = loc.protocol === 'https:' ? 'wss' : 'ws';
  return `${scheme}://${loc.host}/` + (token ? `?token=${encodeURIComponent(token)}` : '');
}

// onUp(ros) runs on every (re)connection: it creates the topics and services on the new Ros object.
// onStatus(connected: bool) is called on every change.
export class Connection {
  constructor(url, onUp, onStatus) {
    this.url = url;
    this.onUp = onUp;
    this.onStatus = onStatus;
    this.ros = null;
    this.connected = false;
    this.attempts = 0;
    this._open();
  }

  _open() {
    const ros = new ROSLIB.Ros({ url: this.url });
    this.ros = ros;
    this.attempts += 1;
    let retried = false;
    const retry = () => {
      if (retried || this.ros !== ros) return;
      retried = true;
      this._set(false);
      try { ros.close(); } catch (e) { /* already closed */ }
      setTimeout(() => this._open(), RECONNECT_S * 1000);
    };
    ros.on('connection', () => {
      if (this.ros !== ros) return;
      this._set(true);
      this.onUp(ros);
    });
    ros.on('close', retry);
    ros.on('error', retry);
  }

  _set(up) {
    if (up !== this.connected) {
      this.connected = up;
      this.onStatus(up);
    }
  }

  topic(name, messageType, opts = {}) {
    return new ROSLIB.Topic({ ros: this.ros, name, messageType, ...opts });
  }

  call(name, serviceType, request = {}) {
    return new Promise((resolve, reject) => {
      if (!this.connected) { reject(new Error('not connected to the bridge')); return; }
      new ROSLIB.Service({ ros: this.ros, name, serviceType }).callService(request, resolve,
        (e) => reject(new Error(String(e))));
    });
  }
}
