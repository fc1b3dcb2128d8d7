"""``usdsprite steer REMAP.usda``: a page on 127.0.0.1 to steer a match and sign it off.

- :mod:`usdsprite.steer.session`: the remap being steered (its takes, target, settings),
  each request's steering checked and re-matched, frames and candidates served;
- :mod:`usdsprite.steer.server`: the page and its requests, behind the door every usdsprite
  page shares (:mod:`usdsprite.web.door`);
- :mod:`usdsprite.steer.steering`: the steering file ``match --steering`` and batch
  manifests read, the command that remakes a steered remap, and the approval.
"""
