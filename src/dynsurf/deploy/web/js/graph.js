// The motion graph as the Player sees it (port of MotionGraph.next_frame / next_edge /
// transition) over the arrays of character.js: next-hop tables, O(1) queries.

export const KINDS = ["step", "loop", "transition"];

/** The requested motion cannot be reached from this frame. */
export class UnreachableError extends Error {
  constructor(message) {
    super(message);
    this.name = "UnreachableError";
  }
}

export class MotionGraph {
  constructor(character) {
    this.character = character;
    const g = character.graph;
    this.g = g;
    this.motions = character.motions;
    this.numNodes = g.nodes;
    this.warpU = g.warpU;
    this.warpV = g.warpV;
    this._index = new Map(this.motions.map((m, i) => [m, i]));
    this._cache = new Array(g.edges);
  }

  motionIndex(motion) {
    const i = this._index.get(motion);
    if (i === undefined) {
      throw new Error(`no motion '${motion}' in the graph (it has: `
        + `${this.motions.join(", ")})`);
    }
    return i;
  }

  _checkNode(node) {
    if (!(Number.isInteger(node) && node >= 0 && node < this.numNodes)) {
      throw new RangeError(`node ${node} out of range [0, ${this.numNodes})`);
    }
    return node;
  }

  motionOf(node) {
    return this.motions[this.g.motionOfNode[this._checkNode(node)]];
  }

  /** Edge number e: {index, src, dst, kind, cost, bv, cl, warpStart, yaw}. */
  edge(e) {
    let got = this._cache[e];
    if (got === undefined) {
      const g = this.g;
      got = Object.freeze({
        index: e, src: g.src[e], dst: g.dst[e], kind: KINDS[g.kind[e]], cost: g.cost[e],
        bv: g.bv[e], cl: g.cl[e], warpStart: g.warpOffsets[e], yaw: g.yaw[e],
      });
      this._cache[e] = got;
    }
    return got;
  }

  /** Default continuation: a step, the clip's loop, or its cheapest outgoing transition. */
  nextFrame(node) {
    return this.edge(this.g.defaultNext[this._checkNode(node)]);
  }

  /** First edge of the cheapest route from `node` into `motion`. */
  nextEdge(node, motion) {
    this._checkNode(node);
    const m = this.motionIndex(motion);
    if (this.g.motionOfNode[node] === m) return this.edge(this.g.defaultNext[node]);
    const e = this.g.nextEdge[node * this.g.numMotions + m];
    if (e === this.g.noEdge) {
      throw new UnreachableError(`motion '${motion}' cannot be reached from node `
        + `${node} ('${this.motionOf(node)}')`);
    }
    return this.edge(e);
  }

  /** The whole cheapest route into `motion` (steps, then the transition); [] when there. */
  transition(node, motion) {
    this._checkNode(node);
    const m = this.motionIndex(motion);
    const route = [];
    let guard = this.numNodes + 1;
    while (this.g.motionOfNode[node] !== m) {
      const e = this.nextEdge(node, motion);
      route.push(e);
      node = e.dst;
      if (--guard < 0) throw new Error("next-hop table has a cycle; rebuild the graph");
    }
    return route;
  }
}
